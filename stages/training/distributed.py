"""Distributed-training pieces shared by the trainers (T2M-GPT, UM-CVAE, DSAG)."""

from __future__ import annotations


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
