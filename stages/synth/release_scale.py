"""How much of a release ``synth --scale F`` writes: a count, or a seeded subset of its items."""

from __future__ import annotations

import numpy as np


def release_count(scale: float, total: int) -> int:
    """How many of a release's ``total`` items ``synth --scale`` writes: ``round(scale * total)``,
    at least one; ``scale`` must be in (0, 1]."""
    if not 0 < scale <= 1:
        raise ValueError(f"--scale must be in (0, 1], got {scale}")
    return max(1, round(scale * total))


def release_subset(scale: float, total: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of a seeded random :func:`release_count` of a release's ``total`` items."""
    return np.sort(rng.permutation(total)[:release_count(scale, total)])
