"""Release-shaped synthetic data (`motionpipe synth --scale F`): MB/s of output.

    .venv/bin/python bench/bench_synth.py --scale 0.01      # figures in docs/scale.md

NTU-120: the one-off setup (motion bank, token tables), the steady-state rate of the writer alone
(one core), and the whole command's rate including setup and file writes. AMASS + BABEL +
HumanML3D: the writer run twice in one process (the first run pays the setup: long motion banks).
ExPose (NTU-X front views): files/s and MB/s after the motion bank is made.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _toy import REPO  # noqa: F401  (puts the repository on sys.path)

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, default=0.01)
    parser.add_argument("--clips", type=int, default=300, help="clips timed for the steady-state figure")
    args = parser.parse_args()
    from stages.synth import ntu_release as rel

    t0 = time.perf_counter()
    rel._grid_tokens(rel._PIXEL_DECIMALS, *rel._PIXEL_RANGE, b" ")
    rel._grid_tokens(rel._XYZ_DECIMALS, *rel._XYZ_RANGE, b" ")
    for action in range(1, 121):
        rel._bank(rel._kind(action), action % 3)
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    names = rel.release_names()[: args.clips]
    t0 = time.perf_counter()
    written = sum(len(rel.skeleton_text(x, [rel.BODY_ID + 17 * p for p in range(x.shape[1])]))
                  for x in (rel.clip_joints(n, rng) for n in names))
    steady = time.perf_counter() - t0
    print(f"setup (banks + tables): {setup:.2f} s")
    print(f"writer, steady state: {len(names)} clips, {written / 1e6:.1f} MB in {steady:.2f} s = "
          f"{written / steady / 1e6:.1f} MB/s on one core")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = rel.synth_ntu_release(Path(tmp), args.scale, 0)
        total = time.perf_counter() - t0
    print(f"synth --scale {args.scale}: {info['files']} files + {info['missing']} listed missing, "
          f"{info['bytes'] / 1e6:.0f} MB in {total:.1f} s = {info['bytes'] / total / 1e6:.1f} MB/s "
          f"(one process, after the setup above)")
    from stages.synth.amass_release import synth_amass_release

    with tempfile.TemporaryDirectory() as tmp:
        for run in ("first (with setup)", "second"):
            t0 = time.perf_counter()
            info = synth_amass_release(Path(tmp) / run[:5], args.scale, 0)
            total = time.perf_counter() - t0
            print(f"amass + babel + humanml3d, {run} run: {info['files']} AMASS files, {info['hml_rows']} index "
                  f"rows, {info['bytes'] / 1e6:.0f} MB in {total:.1f} s = {info['bytes'] / total / 1e6:.1f} MB/s")

    from stages.synth import ntu_release as nr
    from stages.synth.xpose_release import NTU60_ACTIONS, synth_expose_release

    for kind in sorted({nr._kind(a) for a in NTU60_ACTIONS}):  # once per process: the motion bank
        for bank_seed in range(3):
            nr.bank_motion(kind, bank_seed)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = synth_expose_release(Path(tmp), args.scale, 0)
        total = time.perf_counter() - t0
    print(f"expose (NTU-X front views): {info['samples']} samples, {info['files']} files, "
          f"{info['bytes'] / 1e6:.0f} MB in {total:.1f} s = {info['files'] / total:.0f} files/s, "
          f"{info['bytes'] / total / 1e6:.1f} MB/s (after the motion bank)")


if __name__ == "__main__":
    main()
