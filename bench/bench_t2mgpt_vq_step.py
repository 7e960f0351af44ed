"""Benchmark: one T2M-GPT VQ-VAE training step on the CPU (stages/models/t2mgpt_vq.py).

One step = forward + loss + backward + AdamW step, batch 32 x 64 frames x 263 features, ``paper``
preset (19.4 M parameters), in training mode (EMA codebook update included). The loss is the
README's: SmoothL1(pred, gt) + 0.02 commit + 0.5 SmoothL1 on dims 4:67; AdamW(lr 2e-4, betas
(0.9, 0.99)). Figures: seconds per step (median and best of ``--steps`` timed steps after
``--warmup`` untimed ones) with 1 and 2 intra-op threads. Target: at most 1.0 s/step on one thread
and 0.6 s on two (the released implementation's figures on this class of machine). Not a test.

    .venv/bin/python bench/bench_t2mgpt_vq_step.py              # 1 and 2 threads, 10 steps each
    .venv/bin/python bench/bench_t2mgpt_vq_step.py --quick      # 2 steps each, a smoke run
    .venv/bin/python bench/bench_t2mgpt_vq_step.py --fused-adamw      # torch's fused AdamW step
    .venv/bin/python bench/bench_t2mgpt_vq_step.py --threads 4 --preset tiny
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "2")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo root: `import stages`


def time_steps(preset: str, threads: int, batch: int, frames: int, warmup: int, steps: int,
               fused_adamw: bool = False) -> list[float]:
    """Seconds per training step, one figure per timed step."""
    import torch
    from torch.nn import functional as F

    from stages.models.t2mgpt_vq import VQ_PRESETS, VQVAE

    torch.set_num_threads(threads)
    torch.manual_seed(123)
    cfg = VQ_PRESETS[preset]
    net = VQVAE(cfg).train()
    opt = torch.optim.AdamW(net.parameters(), lr=2e-4, betas=(0.9, 0.99), weight_decay=0.0,
                            fused=fused_adamw or None)
    gen = torch.Generator().manual_seed(0)
    batches = [torch.randn(batch, frames, cfg.input_dim, generator=gen) for _ in range(4)]

    def step(x: torch.Tensor) -> None:
        pred, commit, _ = net(x)
        loss = F.smooth_l1_loss(pred, x) + 0.02 * commit + 0.5 * F.smooth_l1_loss(pred[..., 4:67], x[..., 4:67])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for i in range(warmup):
        step(batches[i % len(batches)])
    times = []
    for i in range(steps):
        t0 = time.perf_counter()
        step(batches[i % len(batches)])
        times.append(time.perf_counter() - t0)
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=["paper", "tiny"])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--fused-adamw", action="store_true", help="torch's fused AdamW kernel (default: foreach)")
    ap.add_argument("--quick", action="store_true", help="1 warm-up and 2 timed steps per thread count")
    args = ap.parse_args(argv)
    if args.quick:
        args.warmup, args.steps = 1, 2
    import torch

    adamw = "fused" if args.fused_adamw else "foreach"
    print(f"T2M-GPT VQ-VAE training step, preset {args.preset}, batch {args.batch} x {args.frames} frames, "
          f"{adamw} AdamW; torch {torch.__version__}, {platform.machine()}, {os.cpu_count()} CPUs")
    for threads in args.threads:
        times = time_steps(args.preset, threads, args.batch, args.frames, args.warmup, args.steps, args.fused_adamw)
        print(f"  threads {threads}: {statistics.median(times):.3f} s/step median, {min(times):.3f} best "
              f"({len(times)} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
