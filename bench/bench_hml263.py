"""Benchmark: HumanML3D 263-d feature extraction throughput on one thread (stages/features/hml263.py).

Target: >= 90,000 frames/s for batches of 120-frame clips (the reference notebook's float32 torch
code does about 3,100 frames/s by the issue's figure; not measured here). Not a test: it prints
figures. Thread pools are limited to one thread before numpy/scipy/torch load.

    .venv/bin/python bench/bench_hml263.py            # 64 clips x 120 frames, best of 15
    .venv/bin/python bench/bench_hml263.py --quick    # best of 2, for a smoke run

Inputs: generated motion only (``stages.synth.motion.generate``: walk, jump, wave, sit, throw,
arm raise at 20 fps; SMPL-24's first 22 joints are the t2m joint set, and SMPL's frame is the
HumanML3D joints/ frame), each clip turned by a random yaw and moved by a random offset. Figures:
frames/s = input frames / best wall time, for one clip per call (``hml263_features``), for one
call per batch of 64 (``hml263_features_batch``), in both modes, and for ``recover_from_ric`` on
the (64, 119, 263) batch.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # the repo root: `import stages`

from _toy import best_time  # noqa: E402  (bench/ is on sys.path: the script's folder)
from stages.features.hml263 import (hml263_features, hml263_features_batch,  # noqa: E402
                                    recover_from_ric)

ACTIONS = ("walk", "jump", "wave", "sit", "throw", "arm_raise")


def generated_clips(count: int, frames: int, seed: int = 0) -> list[np.ndarray]:
    """``count`` clips (frames, 22, 3) float64 of procedural motion, randomly turned and moved."""
    import torch  # the synthetic generator converts rotations through kornia

    torch.set_num_threads(1)
    from stages.synth.motion import generate

    rng = np.random.default_rng(seed)
    clips = []
    for i in range(count):
        joints = generate(ACTIONS[i % len(ACTIONS)], frames, fps=20.0, seed=seed + i).joints[0, :, :22]
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        clips.append(joints.astype(np.float64) @ turn.T + rng.uniform(-3, 3, size=3) * (1, 0.1, 1))
    return clips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=64)
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="best of 2 runs")
    args = parser.parse_args(argv)
    repeat = 2 if args.quick else args.repeat

    clips = generated_clips(args.clips, args.frames)
    frames = args.clips * args.frames
    print(f"hml263 benchmark: {args.clips} clips x {args.frames} frames, one thread, best of {repeat}"
          f" ({platform.processor() or platform.machine()}, numpy {np.__version__})")
    for mode in ("compat", "fixed"):
        single = best_time(lambda: [hml263_features(c, mode=mode) for c in clips], repeat, warmup=True)
        batch = best_time(lambda: hml263_features_batch(clips, mode=mode), repeat, warmup=True)
        print(f"  {mode:6s}  single clips {frames / single:>10,.0f} frames/s   "
              f"batch of {args.clips} {frames / batch:>10,.0f} frames/s")
    features = np.stack(hml263_features_batch(clips))
    recover = best_time(lambda: recover_from_ric(features), repeat, warmup=True)
    print(f"  recover_from_ric on ({args.clips}, {args.frames - 1}, 263): "
          f"{features.shape[0] * features.shape[1] / recover:,.0f} frames/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
