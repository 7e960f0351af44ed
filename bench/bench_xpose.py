"""Benchmark: DSAG smoothing and finger refinement throughput on one thread (``stages.xpose``).

Not a test: it prints frames/s (sequence frames, all 52 joints, per second of wall time).
Thread pools (BLAS, XLA) are limited to one thread before numpy/jax load.

    .venv/bin/python bench/bench_xpose.py                 # 1000 sequences x 75 frames
    .venv/bin/python bench/bench_xpose.py --clips 200 --repeat 3

Input: synthetic rotations (drift + jitter, ``--seed``), all frames valid. Each figure is the
best of ``--repeat`` runs; the first jax call per shape includes compilation, reported apart.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1").strip()

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # the repo root: `import stages`

from stages.xpose import fingers, smoothing  # noqa: E402


def synthetic(clips: int, frames: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = np.cumsum(rng.normal(0, 0.03, (clips, frames, 52, 3)), axis=1) + rng.normal(0, 0.08, (clips, frames, 52, 3))
    angle = np.linalg.norm(v, axis=-1)
    return fingers.rodrigues(v / angle[..., None], angle).astype(np.float32)


def best_of(fn, repeat: int) -> tuple[float, float]:
    """(first call seconds, best of ``repeat`` further calls)."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return first, min(times) if times else first


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=75)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    R = synthetic(args.clips, args.frames, args.seed)
    S = smoothing.smooth(R, mode="closed").rotmats
    total = args.clips * args.frames
    cases = [
        ("smooth closed", lambda: smoothing.smooth(R, mode="closed")),
        ("smooth closed (no SVD projection)", lambda: smoothing.smooth(R, mode="closed", orthonormalise=False)),
        ("smooth paper (jaxopt)", lambda: smoothing.smooth(R, mode="paper")),
        ("smooth fidelity", lambda: smoothing.smooth(R, mode="fidelity")),
        ("smooth released (batches of 100)", lambda: smoothing.smooth(R, mode="released", batch_size=100)),
        ("refine-fingers closed", lambda: fingers.refine_fingers(S, mode="closed")),
        ("refine-fingers released", lambda: fingers.refine_fingers(S, mode="released")),
    ]
    print(f"{args.clips} sequences x {args.frames} frames x 52 joints, one thread")
    for name, fn in cases:
        first, best = best_of(fn, args.repeat)
        print(f"  {name:36s} {total / best:12,.0f} frames/s   ({best:.2f} s; first call {first:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
