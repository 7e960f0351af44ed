"""T2M-GPT training losses (humanml3d_t2mgpt.md §5.5, §5.6).

* :func:`vq_loss`: reconstruction + ``commit_weight`` x commitment + ``aux_weight`` x an auxiliary
  reconstruction term on a slice of the 263 dims. The reference's "velocity" term slices dims 4:67,
  the root-relative joint positions (RIC), not the velocity block; ``aux_dims="ric"`` keeps that
  (what the README run trains), ``aux_dims="velocity"`` takes the real local velocities 193:259.
* :func:`corrupt_codes` and :func:`gpt_loss`: the GPT's input corruption (``pkeep``) and its
  cross-entropy over codes + End, averaged per sample, then over the batch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch is imported inside the functions (the CLI stays light)
    import torch

AUX_DIMS = {"ric": (4, 67), "velocity": (193, 259), "none": None}
RECONS = ("l1_smooth", "l1", "l2")


def _recons(kind: str):
    import torch.nn.functional as F

    if kind == "l1_smooth":
        return lambda a, b: F.smooth_l1_loss(a, b, beta=1.0)
    if kind == "l1":
        return F.l1_loss
    if kind == "l2":
        return F.mse_loss
    raise ValueError(f"recons must be one of {RECONS}, not {kind!r}")


def vq_loss(pred: "torch.Tensor", gt: "torch.Tensor", commit: "torch.Tensor", *, recons: str = "l1_smooth",
            aux_dims: str = "ric", aux_weight: float = 0.5, commit_weight: float = 0.02
            ) -> tuple["torch.Tensor", dict[str, "torch.Tensor"]]:
    """(total loss, parts) of one VQ-VAE batch on normalised features (B, T, 263).

    parts: ``recons`` (on all dims), ``commit`` (unweighted), ``aux`` (unweighted, on ``aux_dims``;
    0 when ``"none"``) and ``loss`` (the total), all detached scalars.
    """
    if pred.shape != gt.shape:
        raise ValueError(f"vq_loss: prediction {tuple(pred.shape)} and target {tuple(gt.shape)} differ")
    if aux_dims not in AUX_DIMS:
        raise ValueError(f"aux_dims must be one of {sorted(AUX_DIMS)}, not {aux_dims!r}")
    fn = _recons(recons)
    rec = fn(pred, gt)
    span = AUX_DIMS[aux_dims]
    if span is not None:
        if gt.shape[-1] < span[1]:
            raise ValueError(f"vq_loss: aux_dims={aux_dims!r} needs {span[1]} feature dims, got {gt.shape[-1]}")
        aux = fn(pred[..., span[0]:span[1]], gt[..., span[0]:span[1]])
    else:
        aux = rec.new_zeros(())
    commit = commit.reshape(())
    total = rec + commit_weight * commit + aux_weight * aux
    parts = {"loss": total.detach(), "recons": rec.detach(), "commit": commit.detach(), "aux": aux.detach()}
    return total, parts


def corrupt_codes(idx: "torch.Tensor", pkeep: float, num_vq: int, generator: "torch.Generator") -> "torch.Tensor":
    """Keep each token with probability ``pkeep`` (``-1``: one probability drawn uniformly in [0, 1)
    for the batch), replace the others by uniform random codes in ``[0, num_vq)``.

    All draws come from ``generator`` on the CPU (then moved to ``idx.device``), so the result is
    the same on every device and for any split of the batch across ranks.
    """
    import torch

    if pkeep == -1:
        pkeep = float(torch.rand((), generator=generator))
    elif not 0.0 <= pkeep <= 1.0:
        raise ValueError(f"pkeep must be in [0, 1] or -1, not {pkeep!r}")
    keep = torch.rand(idx.shape, generator=generator) < pkeep
    random_codes = torch.randint(0, num_vq, idx.shape, generator=generator, dtype=torch.int64)
    return torch.where(keep.to(idx.device), idx, random_codes.to(idx.device))


def gpt_loss(logits: "torch.Tensor", target: "torch.Tensor", lengths: "torch.Tensor"
             ) -> tuple["torch.Tensor", dict[str, "torch.Tensor"]]:
    """Cross-entropy over positions ``0..length`` (the codes and End) of each sample, averaged per
    sample, then over the batch. ``logits`` (B, L, V), ``target`` (B, L) int64, ``lengths`` (B,).

    parts: ``loss`` and ``acc`` (greedy accuracy over the scored positions), detached.
    """
    import torch
    import torch.nn.functional as F

    B, L, V = logits.shape
    if target.shape != (B, L):
        raise ValueError(f"gpt_loss: logits {tuple(logits.shape)} and target {tuple(target.shape)} differ")
    if int(lengths.max()) + 1 > L:
        raise ValueError(f"gpt_loss: a length {int(lengths.max())} + End does not fit in {L} positions")
    scored = torch.arange(L, device=logits.device)[None, :] <= lengths.to(logits.device)[:, None]  # (B, L)
    safe_target = torch.where(scored, target, torch.zeros_like(target))  # Pad ids may exceed V - 1
    ce = F.cross_entropy(logits.reshape(B * L, V).float(), safe_target.reshape(-1), reduction="none").reshape(B, L)
    weights = scored.to(ce.dtype)
    per_sample = (ce * weights).sum(1) / weights.sum(1)
    loss = per_sample.mean()
    correct = ((logits.argmax(-1) == target) & scored).sum()
    acc = correct.to(torch.float32) / scored.sum().to(torch.float32)
    return loss, {"loss": loss.detach(), "acc": acc.detach()}
