"""Benchmark: skeleton preview rendering (stages/preview) on one thread. Not a test: it prints figures.

    .venv/bin/python bench/bench_preview.py            # 300-frame clips, best of 5
    .venv/bin/python bench/bench_preview.py --quick    # 60-frame clips, best of 2

Inputs: a generated walking-like 22-joint clip (one actor) and a two-actor 25-joint clip, in the
canonical frame. Figures: frames/s of ``render_view`` (projection + OpenCV drawing) at 320×240 and
640×480, with and without the depth buffer, and the seconds to encode a 60-frame GIF (the bulk of a
``preview_*`` stage's time per class).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402

import numpy as np  # noqa: E402
from _toy import best_time  # noqa: E402  (bench/ is on sys.path: the script's folder)


def _clip(frames: int, actors: int, joints: int, seed: int) -> np.ndarray:
    """(P, T, J, 3) joints: a standing skeleton-like cloud swaying and walking forward."""
    rng = np.random.default_rng(seed)
    base = np.stack([rng.uniform(-0.3, 0.3, joints), np.linspace(0.0, 1.7, joints), rng.uniform(-0.1, 0.1, joints)], -1)
    t = np.arange(frames)[:, None, None] / 20.0
    out = []
    for a in range(actors):
        sway = 0.05 * np.sin(2 * np.pi * t + rng.uniform(0, 2 * np.pi, (1, joints, 1)))
        walk = np.concatenate([np.zeros_like(t), np.zeros_like(t), 0.8 * t], -1) + np.array([1.0 * a, 0, 0])
        out.append(base[None] + sway + walk)
    return np.stack(out).astype(np.float32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    frames, repeat = (60, 2) if args.quick else (300, 5)
    import cv2

    cv2.setNumThreads(1)
    from stages.preview import render_view, view_from_joints
    from stages.preview.writers import encode_gif

    one = view_from_joints(_clip(frames, 1, 22, 0)[0], clip_id="one", skeleton="t2m22", label="walk")
    two = view_from_joints(_clip(frames, 2, 25, 1), clip_id="two", skeleton="ntu25", label="handshake")
    print(f"preview rendering, {frames}-frame clips, best of {repeat}, one thread")
    for name, view in (("1 actor, 22 joints", one), ("2 actors, 25 joints", two)):
        for w, h, depth in ((320, 240, False), (320, 240, True), (640, 480, False)):
            s = best_time(lambda: render_view(view, w, h, with_depth=depth), repeat)
            print(f"  {name:20s} {w}x{h}{' +depth' if depth else '       '}  {frames / s:8.0f} frames/s")
    frames60 = render_view(one, 320, 240, indices=np.linspace(0, frames - 1, 60).astype(int)).frames
    s = best_time(lambda: encode_gif(frames60, 15.0), repeat)
    print(f"  GIF encoding, 60 frames 320x240: {s:.3f} s")


if __name__ == "__main__":
    main()
