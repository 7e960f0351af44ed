"""Benchmark: shard-set reading (stages/shards/torch_data.py) vs one-file-per-clip HumanML3D loading.

Builds N synthetic clips (T in [40, 200), (T, 263) float32 features, (T, 22, 3) float32 joints,
1-3 captions) twice in a temporary folder: as a HumanML3D folder (``new_joint_vecs/<id>.npy``,
``new_joints/<id>.npy``, ``texts/<id>.txt``) and as a shard set (``motion``, ``joints``, JSON).
Not a test: it prints figures, single process, one thread.

    .venv/bin/python bench/bench_shards.py              # 2,000 clips, 500 per shard
    .venv/bin/python bench/bench_shards.py --quick      # 300 clips, a smoke run

Figures (samples/s, every item once, the same random order for both):

* (a) folder: per item ``np.load`` of the clip's two ``.npy`` files and a read + ``#`` split of its
  text file, as the T2M-GPT / text-to-motion loaders read ``new_joint_vecs/<id>.npy`` one clip at a
  time (humanml3d_t2mgpt.md §5.1-§5.2; the same per-file work, without their try/except).
* (b) ``ShardMapDataset[i]``: index offsets, one ``pread`` per sample, torch tensors out.
* ``ShardSet.sample(i)`` (the format reader) for comparison, and ``ShardMapDataset`` with the T2M-GPT
  VQ options (window 64, unit_length 4, normalised).
* streaming: ``ShardIterableDataset`` (no shuffle) MB/s of shard bytes.

Page cache: "cold" passes first write back dirty pages (``os.sync``) and then evict every file of
the layout being measured with ``posix_fadvise(POSIX_FADV_DONTNEED)`` (no root needed). That drops
file data pages, not the directory/inode caches, and a virtual disk may still be cached by the
host, so this is cold-ish; ``fincore`` (util-linux), when present, reports what stayed resident.
"Warm" passes run after a full read, best of ``--repeat``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

WORDS = ("a", "person", "walks", "forward", "turns", "left", "jumps", "waves", "slowly", "then", "sits", "down")


def build(root: Path, clips: int, per_shard: int, seed: int = 0) -> tuple[Path, Path]:
    """Write the folder layout and the shard set of ``clips`` generated clips; return both roots."""
    from stages.shards.format import encode_sample, write_shard, write_shard_set

    rng = np.random.default_rng(seed)
    folder, shards_root = root / "HumanML3D", root / "shards"
    for sub in ("new_joint_vecs", "new_joints", "texts"):
        (folder / sub).mkdir(parents=True)
    shards, pending = [], []
    for i in range(clips):
        clip = f"{i:06d}"
        T = int(rng.integers(40, 200))
        motion = rng.standard_normal((T, 263)).astype(np.float32)
        joints = rng.standard_normal((T, 22, 3)).astype(np.float32)
        captions = [" ".join(rng.choice(WORDS, size=int(rng.integers(4, 10)))) for _ in range(int(rng.integers(1, 4)))]
        np.save(folder / "new_joint_vecs" / f"{clip}.npy", motion)
        np.save(folder / "new_joints" / f"{clip}.npy", joints)
        (folder / "texts" / f"{clip}.txt").write_text(
            "".join(f"{c}#{' '.join(w + '/NOUN' for w in c.split())}#0.0#0.0\n" for c in captions))
        meta = {"clip_id": clip, "length": T, "fps": 20.0, "captions": captions, "split": "train"}
        pending.append(encode_sample(clip, {"motion": motion, "joints": joints}, meta))
        if len(pending) == per_shard or i == clips - 1:
            shards.append(write_shard(pending, f"shard-{len(shards):05d}.tar"))
            pending = []
    view = {"view": "bench", "version": "1", "description": "synthetic 263 + joints",
            "tensors": {"motion": {"dtype": "float32", "shape": [None, 263]},
                        "joints": {"dtype": "float32", "shape": [None, 22, 3]}}}
    write_shard_set(shards_root, view, {"train": shards},
                    stats={"mean": np.zeros(263, np.float32), "std": np.ones(263, np.float32)})
    return folder, shards_root


def files_of(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def evict(files: list[Path]) -> None:
    """Drop the files' data pages from the page cache (cold-ish start)."""
    os.sync()
    for path in files:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def resident(files: list[Path]) -> str:
    """Share of the files' pages in the page cache, from ``fincore`` (or "n/a")."""
    if not shutil.which("fincore"):
        return "n/a"
    sample = files[:: max(1, len(files) // 200)]
    out = subprocess.run(["fincore", "--bytes", "--noheadings", "--raw", "-o", "RES,SIZE", *map(str, sample)],
                         capture_output=True, text=True)
    pairs = [line.split() for line in out.stdout.splitlines() if line.strip()]
    res, size = (sum(int(p[k]) for p in pairs) for k in (0, 1))
    return f"{100 * res / max(size, 1):.0f}%"


def load_folder_item(folder: Path, clip: str) -> dict:
    """One item the way the HumanML3D loaders read it: one np.load per array file, text split on #."""
    motion = np.load(folder / "new_joint_vecs" / f"{clip}.npy")
    joints = np.load(folder / "new_joints" / f"{clip}.npy")
    with open(folder / "texts" / f"{clip}.txt") as f:
        captions = [line.strip().split("#")[0] for line in f]
    return {"motion": motion, "joints": joints, "captions": captions}


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=2000)
    parser.add_argument("--per-shard", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="300 clips, one repeat")
    parser.add_argument("--dir", type=Path, default=None, help="where to build (default: a temp folder)")
    args = parser.parse_args(argv)
    if args.quick:
        args.clips, args.per_shard, args.repeat = 300, 100, 1

    import torch

    torch.set_num_threads(1)
    from stages.shards.format import ShardSet
    from stages.shards.torch_data import ShardIterableDataset, ShardMapDataset

    tmp = Path(tempfile.mkdtemp(prefix="bench_shards_", dir=args.dir))
    try:
        t0 = time.perf_counter()
        folder, shards_root = build(tmp, args.clips, args.per_shard)
        folder_files, shard_files = files_of(folder), files_of(shards_root / "train")
        mb = sum(p.stat().st_size for p in shard_files if p.suffix == ".tar") / 1e6
        print(f"shard benchmark: {args.clips} clips, {len(shard_files) // 2} shards ({mb:.1f} MB), built in "
              f"{time.perf_counter() - t0:.1f} s; {platform.machine()}, numpy {np.__version__}, torch "
              f"{torch.__version__}, one thread, in {tmp}")
        ids = [f"{i:06d}" for i in range(args.clips)]
        order = np.random.default_rng(1).permutation(args.clips)
        mapped = ShardMapDataset(shards_root, "train", crop="start")
        assert mapped.keys() == ids
        windows = ShardMapDataset(shards_root, "train", window=64, unit_length=4, normalize="", seed=0)
        reader = ShardSet(shards_root, "train")
        order = order.tolist()

        def each(get):  # every item once; each is dropped before the next, as a training loop does
            def run():
                for i in order:
                    get(i)
            return run

        def batches(ds, size: int = 32):  # what DataLoader(batch_size=32) calls: __getitems__
            def run():
                for k in range(0, len(order), size):
                    ds.__getitems__(order[k:k + size])
            return run

        runs = {
            "(a) folder np.load per item": (folder_files, each(lambda i: load_folder_item(folder, ids[i]))),
            "(b) ShardMapDataset[i]": (shard_files, each(mapped.__getitem__)),
            "    __getitems__, batches of 32": (shard_files, batches(mapped)),
            "    ShardSet.sample(i)": (shard_files, each(reader.sample)),
            "    ShardMapDataset, VQ crop": (shard_files, each(windows.__getitem__)),
        }
        rates: dict[str, tuple[float, float]] = {}
        for name, (files, fn) in runs.items():
            fn()  # warm-up: imports, descriptors
            cold = []
            for _ in range(args.repeat):
                evict(files)
                left = resident(files)
                cold.append(timed(fn))
            warm = min(timed(fn) for _ in range(args.repeat))
            rates[name] = (args.clips / min(cold), args.clips / warm)
            print(f"  {name:32s} cold {rates[name][0]:>9,.0f} samples/s   warm {rates[name][1]:>9,.0f} samples/s"
                  f"   (resident after eviction: {left})")
        a, b = rates["(a) folder np.load per item"], rates["(b) ShardMapDataset[i]"]
        c = rates["    __getitems__, batches of 32"]
        print(f"  ratio (b)/(a): cold {b[0] / a[0]:.1f}x, warm {b[1] / a[1]:.1f}x; batches of 32: cold "
              f"{c[0] / a[0]:.1f}x, warm {c[1] / a[1]:.1f}x (target >= 3x)")

        for verify in (True, False):
            stream = ShardIterableDataset(shards_root, "train", shuffle=False, verify=verify)

            def drain() -> None:
                assert sum(1 for _ in stream) == args.clips

            evict(shard_files)
            cold = timed(drain)
            warm = min(timed(drain) for _ in range(args.repeat))
            print(f"  streaming, verify={verify!s:5s}  cold {mb / cold:>5,.0f} MB/s "
                  f"({args.clips / cold:>6,.0f} samples/s)   warm {mb / warm:>5,.0f} MB/s "
                  f"({args.clips / warm:>6,.0f} samples/s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
