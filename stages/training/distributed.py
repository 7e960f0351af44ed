"""Distributed-training pieces shared by the trainers (T2M-GPT, UM-CVAE, DSAG): the process group
(:func:`setup`, :func:`barrier`) and global-batch BatchNorm (:func:`sync_batchnorm`)."""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass


@dataclass
class Dist:
    """This process's place in the run: rank, world size and torch device."""

    rank: int = 0
    world: int = 1
    device: str = "cpu"

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup(device: str) -> Dist:
    """This process's :class:`Dist`; when ``WORLD_SIZE`` > 1 (``torchrun``) the process group is
    initialised here, once per process (``nccl`` on CUDA, ``gloo`` on CPU)."""
    import torch
    import torch.distributed as dist

    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but torch.cuda.is_available() is False")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and dist.is_available() and not dist.is_initialized():
        # once per process: a second init on torchrun's store could meet stale keys of the first
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        atexit.register(_destroy_group)
    if dist.is_available() and dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
    else:
        rank, world = 0, 1
    if device == "cuda" and world > 1:
        local = int(os.environ.get("LOCAL_RANK", rank % max(1, torch.cuda.device_count())))
        device = f"cuda:{local}"
        torch.cuda.set_device(local)
    return Dist(rank, world, device)


def _destroy_group() -> None:
    import torch.distributed as dist

    if dist.is_initialized():
        dist.destroy_process_group()


def barrier(d: Dist) -> None:
    if d.world > 1:
        import torch.distributed as dist

        dist.barrier()


def sync_batchnorm(model) -> None:
    """Make every BatchNorm of ``model`` normalise (and update its running statistics) with the
    statistics of the global batch over all ranks (equal local batches), differentiably.
    ``nn.SyncBatchNorm`` does this on GPUs only; this works with gloo on CPU too. Patches the
    instances' ``forward``; eval mode is unchanged."""
    import torch
    import torch.distributed as dist
    from torch import nn

    class _Sum(torch.autograd.Function):
        """All-reduce (sum) over ranks; the gradient is summed over ranks too."""

        @staticmethod
        def forward(ctx, t):
            t = t.clone()
            dist.all_reduce(t)
            return t

        @staticmethod
        def backward(ctx, grad):
            grad = grad.clone()
            dist.all_reduce(grad)
            return grad

    for bn in model.modules():
        if isinstance(bn, nn.modules.batchnorm._BatchNorm):
            bn.forward = _global_batchnorm(bn, bn.forward, _Sum.apply, dist.get_world_size())


def _global_batchnorm(bn, local, all_reduce, world: int):
    import torch

    def forward(x):
        if not bn.training:
            return local(x)
        dims = [0, *range(2, x.ndim)]
        shape = [1, -1] + [1] * (x.ndim - 2)
        n = x.numel() // x.shape[1] * world
        mean = all_reduce(x.sum(dims)) / n
        centred = x - mean.view(shape)
        var = all_reduce((centred * centred).sum(dims)) / n   # biased, as BatchNorm normalises
        if bn.track_running_stats:
            with torch.no_grad():
                bn.num_batches_tracked += 1
                m = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
                bn.running_mean.lerp_(mean.detach(), m)
                bn.running_var.lerp_(var.detach() * (n / max(n - 1, 1)), m)
        y = centred * torch.rsqrt(var.view(shape) + bn.eps)
        return y * bn.weight.view(shape) + bn.bias.view(shape) if bn.affine else y

    return forward
