"""Benchmark: tar shard sets (stages/shards/format.py) on one thread. Not a test: it prints figures.

    .venv/bin/python bench/bench_shard_format.py            # 2,000 samples, T in [80, 120], 250 per shard
    .venv/bin/python bench/bench_shard_format.py --quick    # 200 samples, for a smoke run

Inputs: generated float32 (T, 263) motion plus a JSON member (captions, labels, length, fps) per sample.
Figures (best of 3 passes, files warm in the page cache): write MB/s (encode + write_shard + write_shard_set),
random-access samples/s (``ShardSet.sample`` over a seeded permutation, and shuffled within each shard
with shards in order), streaming MB/s of uncompressed tar
(``ShardSet.iter_shard`` with and without the sha256 check), the same for ``.tar.zst`` shards, webdataset's
own streaming decode for comparison, and the per-member cost of ``decode_npy`` vs ``np.load``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from stages.shards.format import ShardSet, decode_npy, encode_sample, write_shard, write_shard_set  # noqa: E402

VIEW = {"view": "bench", "version": "1", "description": "benchmark",
        "tensors": {"motion": {"dtype": "float32", "shape": [None, 263]}}}


def best(fn, repeat=3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def make_clips(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        t = int(rng.integers(80, 121))
        yield (f"bench/{k:06d}", {"motion": rng.standard_normal((t, 263)).astype(np.float32)},
               {"captions": [f"a person does thing {k}"], "labels": [k % 7], "length": t, "fps": 20})


def build(root: Path, n: int, per_shard: int, compression: str) -> float:
    enc = [encode_sample(*c) for c in make_clips(n)]
    shards = (write_shard(enc[k:k + per_shard], f"shard-{k // per_shard:05d}", compression)
              for k in range(0, n, per_shard))
    write_shard_set(root, VIEW, {"train": shards})
    return sum(len(d) for s in enc for _, d in s)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n, per_shard = (200, 50) if args.quick else (2000, 250)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
          f"{n} samples, {per_shard} per shard")
    with tempfile.TemporaryDirectory() as tmp:
        for compression in ("none", "zstd"):
            root = Path(tmp) / compression
            t0 = time.perf_counter()
            payload = build(root, n, per_shard, compression)
            t_write = time.perf_counter() - t0
            ss = ShardSet(root, "train")
            stored = sum(p.stat().st_size for p in ss.shard_paths())
            tar_mb = sum(ix["tar_bytes"] for ix in ss._indexes) / 1e6
            print(f"[{compression}] {stored / 1e6:.1f} MB stored, {tar_mb:.1f} MB tar, write "
                  f"{payload / 1e6 / t_write:.0f} MB/s of members ({t_write:.2f} s)")
            rng = np.random.default_rng(1)
            ends = np.cumsum(ss.shard_sample_counts())
            orders = {"random": rng.permutation(len(ss)),  # shuffled within each shard, shards in order:
                      "shard-grouped": np.concatenate([s + rng.permutation(e - s) for s, e in
                                                       zip(np.r_[0, ends[:-1]], ends)])}
            for label, order in orders.items():
                if compression == "zstd" and label == "random":
                    order = order[:100]  # each miss of the 2-shard cache decompresses a whole shard

                def random_access():
                    for i in order:
                        ss.sample(int(i))

                t = best(random_access, repeat=3 if len(order) > 100 else 1)
                print(f"[{compression}] {label} access: {len(order) / t:,.0f} samples/s "
                      f"({tar_mb * len(order) / len(ss) / t:.0f} MB/s of tar)")
            for verify in (True, False):
                def stream():
                    for j in range(len(ss.shard_paths())):
                        for _ in ss.iter_shard(j, verify=verify):
                            pass

                t = best(stream)
                print(f"[{compression}] iter_shard(verify={verify}): {tar_mb / t:.0f} MB/s of tar, "
                      f"{len(ss) / t:,.0f} samples/s")
        try:
            import webdataset as wds
        except ImportError:
            wds = None
        if wds is not None:
            urls = [str(p) for p in ShardSet(Path(tmp) / "none").shard_paths()]

            def wds_stream():
                for _ in wds.WebDataset(urls, shardshuffle=False, empty_check=False).decode():
                    pass

            t = best(wds_stream)
            print(f"[none] webdataset {wds.__version__} WebDataset(...).decode(): {tar_mb / t:.0f} MB/s, "
                  f"{n / t:,.0f} samples/s")
    buf = io.BytesIO()
    np.save(buf, np.random.default_rng(2).standard_normal((100, 263)).astype(np.float32))
    raw, writable = buf.getvalue(), bytearray(buf.getvalue())
    reps = 20000 if not args.quick else 2000
    for label, fn in [("np.load(BytesIO)", lambda: np.load(io.BytesIO(raw), allow_pickle=False)),
                      ("decode_npy(bytes)", lambda: decode_npy(raw)),
                      ("decode_npy(bytearray)", lambda: decode_npy(writable))]:
        t = best(lambda: [fn() for _ in range(reps)])
        print(f"decode (100, 263) float32: {label}: {t / reps * 1e6:.1f} us")


if __name__ == "__main__":
    main()
