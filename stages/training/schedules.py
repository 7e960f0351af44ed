"""Learning-rate schedules of the T2M-GPT runs (humanml3d_t2mgpt.md §5.5, §5.6).

:func:`warmup_multistep`: step ``i`` (0-based, every optimiser step counted) uses
``lr * (i + 1) / (warmup + 1)`` while ``i < warmup``, then ``lr * gamma ** k`` where ``k`` is the
number of milestones ``m`` with ``i - warmup >= m`` (milestones count the steps after the warm-up, as
the reference's separate warm-up loop does). The reference runs 999 warm-up steps at ``lr * (i + 1) /
1001`` for ``i = 1..999`` and keeps the last warm-up value (``1000/1001 lr``) afterwards; here the
warm-up is ``warmup`` steps (``i = 0..warmup-1``) and then exactly ``lr``.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence


def lr_factor(step: int, warmup_iters: int, milestones: Sequence[int], gamma: float) -> float:
    """The multiplier of the base learning rate at optimiser step ``step`` (0-based)."""
    if step < warmup_iters:
        return (step + 1) / (warmup_iters + 1)
    return float(gamma) ** bisect.bisect_right(sorted(milestones), step - warmup_iters)


def warmup_multistep(optimizer, warmup_iters: int, milestones: Sequence[int], gamma: float):
    """A ``LambdaLR`` applying :func:`lr_factor`; call ``scheduler.step()`` after each optimiser step.

    Its ``state_dict()`` holds plain numbers only (the factor is a closure, not stored), so
    checkpoints load with ``torch.load(weights_only=True)``."""
    import torch

    if warmup_iters < 0 or any(m < 0 for m in milestones):
        raise ValueError(f"warmup ({warmup_iters}) and milestones ({list(milestones)}) must be >= 0")
    ms = tuple(sorted(int(m) for m in milestones))

    def factor(step: int) -> float:
        return lr_factor(step, warmup_iters, ms, gamma)

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
