"""Benchmark: NTU ``.skeleton`` parsing throughput on one core (``parse_skeleton_bytes``).

Target: >= 150 MB/s on one core for a large file (a common line-by-line reader does ~20 MB/s).
Not a test: it prints figures. Thread pools are limited to one thread before numpy/pyarrow load.

    .venv/bin/python bench/bench_ntu_parse.py               # ~50 MB synthetic file + real samples
    .venv/bin/python bench/bench_ntu_parse.py --mb 10 --repeat 3
    .venv/bin/python bench/bench_ntu_parse.py --official [DIR]   # + the official reader, same files

Inputs: the real samples in ../shared/samples/ntu when present; a synthetic 2-body, 300-frame
file written by ``stages.synth.ntu_writer`` (CRLF, the samples' number format); and that clip's
300 frames repeated into one ~``--mb`` MB file. Each figure is the best of ``--repeat`` runs
(bytes in / wall time). The naive reference is a line-by-line ``float()`` reader (bodyIDs kept as
ints), the usual way these files are read.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "ARROW_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # the repo root: `import stages`

from _toy import best_time  # noqa: E402  (bench/ is on sys.path: the script's folder)
from stages.readers import ntu  # noqa: E402
from stages.synth.ntu_writer import skeleton_bytes, synth_clip  # noqa: E402

try:
    import pyarrow as pa  # noqa: E402

    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)
except ImportError:
    pa = None

SAMPLES = REPO.parent / "shared" / "samples" / "ntu"


def naive_parse(data: bytes) -> list[list[tuple[list, list]]]:
    """The common reader: split lines, ``int``/``float`` per field, lists of lists."""
    lines = data.decode("ascii").splitlines()
    i = 0
    n_frames = int(lines[i])
    i += 1
    frames = []
    for _ in range(n_frames):
        n_bodies = int(lines[i])
        i += 1
        bodies = []
        for _ in range(n_bodies):
            head = lines[i].split()
            header = [int(head[0])] + [float(v) for v in head[1:]]
            n_joints = int(lines[i + 1])
            i += 2
            joints = [[float(v) for v in lines[i + j].split()] for j in range(n_joints)]
            i += n_joints
            bodies.append((header, joints))
        frames.append(bodies)
    return frames


MAX_SLOTS = 4  # the official Python port's body slots


def official_port(data: bytes) -> dict[str, np.ndarray]:
    """Our own copy of the official Python port's algorithm (sources.md §1.3: NTURGB-D
    Python/txt2npy.py): read lines, four body slots filled in the order bodies are listed, a frame
    with no body left as zeros, xyz / depth-xy / rgb-xy per slot, never-used slots dropped."""
    lines = data.decode("ascii").splitlines()
    n_frames = int(lines[0])
    xyz = np.zeros((MAX_SLOTS, n_frames, 25, 3))
    depth = np.zeros((MAX_SLOTS, n_frames, 25, 2))
    rgb = np.zeros((MAX_SLOTS, n_frames, 25, 2))
    counts = []
    pos = 1
    for f in range(n_frames):
        n_bodies = int(lines[pos])
        pos += 1
        counts.append(n_bodies)
        for b in range(n_bodies):
            pos += 1  # the body's info line
            n_joints = int(lines[pos])
            pos += 1
            for j in range(n_joints):
                fields = lines[pos].split()
                pos += 1
                if b < MAX_SLOTS:
                    xyz[b, f, j] = [float(v) for v in fields[0:3]]
                    depth[b, f, j] = [float(v) for v in fields[3:5]]
                    rgb[b, f, j] = [float(v) for v in fields[5:7]]
    used = max(counts, default=0)
    return {"skel_body": xyz[:used], "depth_body": depth[:used], "rgb_body": rgb[:used],
            "nbodys": np.asarray(counts)}


def official_comparison(folder: Path, repeat: int) -> None:
    """Our parser and the official port side by side on every ``.skeleton`` file of ``folder``."""
    files = [f.read_bytes() for f in sorted(folder.glob("*.skeleton"))]
    if not files:
        raise SystemExit(f"{folder}: no .skeleton files")
    size = sum(len(d) for d in files)
    for d, f in zip(files[:50], sorted(folder.glob("*.skeleton"))):  # both read the same numbers
        ours, theirs = ntu.parse_skeleton_bytes(d, f.name), official_port(d)
        first = ours.slot == 0
        np.testing.assert_allclose(ours.xyz[first], theirs["skel_body"][0][ours.frame[first]], rtol=0, atol=1e-12)
    t_ours = best_time(lambda: [ntu.parse_skeleton_bytes(d, "x") for d in files], repeat)
    t_port = best_time(lambda: [official_port(d) for d in files], max(1, min(repeat, 2)))
    print(f"{len(files)} files, {size / 1e6:.1f} MB from {folder}: ours {rate(size, t_ours):.1f} MB/s, "
          f"official port {rate(size, t_port):.1f} MB/s: {t_port / t_ours:.1f}x")


def rate(nbytes: int, seconds: float) -> float:
    return nbytes / seconds / 1e6


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mb", type=float, default=50.0, help="size of the large synthetic file (default 50)")
    p.add_argument("--repeat", type=int, default=5, help="runs per figure; the best counts (default 5)")
    p.add_argument("--official", metavar="DIR", nargs="?", const="",
                   help="also time the official reader's algorithm against ours on the .skeleton files of DIR "
                        "(default: a fresh `synth --scale 0.002` set)")
    args = p.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})  # one core
    except (AttributeError, OSError):
        pass
    print(f"backends: {', '.join(ntu.BACKENDS)} (default {ntu.BACKENDS[0]}); numpy {np.__version__}"
          + (f", pyarrow {pa.__version__}" if pa is not None else ", no pyarrow"))

    clip = skeleton_bytes(synth_clip(300, 2, seed=1))
    copies = max(1, round(args.mb * 1e6 / len(clip)))
    large = skeleton_bytes(synth_clip(300, 2, seed=1) * copies)
    inputs: list[tuple[str, list[bytes]]] = []
    if SAMPLES.is_dir():
        real = [f.read_bytes() for f in sorted(SAMPLES.glob("*.skeleton"))]
        if real:
            inputs.append((f"real samples ({len(real)} files)", real))
    inputs.append(("synthetic 2-body 300-frame file", [clip]))
    inputs.append((f"synthetic large file ({300 * copies} frames)", [large]))

    headline = 0.0
    for label, files in inputs:
        size = sum(len(d) for d in files)
        for backend in ntu.BACKENDS:
            for d in files:  # warm-up, and a check that it parses
                ntu.parse_skeleton_bytes(d, label, backend=backend)
            t = best_time(lambda: [ntu.parse_skeleton_bytes(d, label, backend=backend) for d in files], args.repeat)
            print(f"{label:42s} {size / 1e6:8.2f} MB  {backend:6s} {rate(size, t):7.1f} MB/s")
            if files is inputs[-1][1] and backend == ntu.BACKENDS[0]:
                headline = rate(size, t)
        naive_files = files if size < 5e6 else [clip] * 4  # the naive reader is slow: time 4 clips
        naive_size = sum(len(d) for d in naive_files)
        t = best_time(lambda: [naive_parse(d) for d in naive_files], max(1, min(args.repeat, 3)))
        print(f"{label:42s} {naive_size / 1e6:8.2f} MB  naive  {rate(naive_size, t):7.1f} MB/s")
    print(f"NTU parse: {headline:.0f} MB/s (one core)")
    if args.official is not None:
        if args.official:
            official_comparison(Path(args.official), args.repeat)
        else:
            import tempfile

            from stages.synth.ntu_release import synth_ntu_release

            with tempfile.TemporaryDirectory() as tmp:
                synth_ntu_release(Path(tmp), 0.002, 0)
                official_comparison(Path(tmp) / "ntu", args.repeat)


if __name__ == "__main__":
    main()
