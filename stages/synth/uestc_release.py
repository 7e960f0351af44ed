"""Release-shaped synthetic UESTC as ACTOR ships it (``motionpipe synth --scale F --sources uestc``).

* **Names**: 25,600 ``a{action}_d{view}_p{subject:03d}_c{side}_color.avi`` names, as the release's
  list has (sources.md §3.2 [V]): 40 actions (0-based) x 8 views x 2 sides x 40 subjects each, so
  3,200 per view, 12,800 per side and all 118 subjects appear. Which subject filmed which
  (action, view, side) in the real list is not reproduced [I]. ``--scale F`` keeps a seeded random
  ``round(F * 25600)`` of them, written in the list's lexicographic order.
* **Lengths** [I]: log-normal, median 90 frames, clipped to 40-300.
* **Content**: a window of a procedural motion per video (``motion.bank_window``), SPIN-49 joints and a
  weak-perspective camera, as ``synth --clips`` writes them; side-2 view-8 videos are included and
  the reader drops them, as with the release.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo
from stages.synth.release_scale import release_subset
from stages.synth.spin49 import smpl_to_spin49

RELEASE_VIDEOS = 25_600
ACTIONS, VIEWS, SIDES, SUBJECTS_PER_CELL, SUBJECTS = 40, 8, 2, 40, 118


def release_cells() -> list[tuple[int, int, int, int]]:
    """(action, view, subject, side) of every release video; unique, 40 subjects per cell."""
    cells = []
    for action in range(ACTIONS):
        for view in range(1, VIEWS + 1):
            for side in range(1, SIDES + 1):
                for k in range(SUBJECTS_PER_CELL):  # 3k mod 118 differs for k < 40: distinct subjects
                    cells.append((action, view, 1 + (3 * k + 7 * action + 11 * view + 13 * side) % SUBJECTS, side))
    return cells


def synth_uestc_release(root: Path, scale: float, seed: int = 0) -> dict[str, Any]:
    """``root/uestc``: ``vibe_cache_refined.pkl`` and ``info/*.txt`` for the chosen videos."""
    from stages.readers.uestc import FPS
    from stages.synth.uestc_writer import sorted_by_name, write_uestc_actor

    cells = release_cells()
    keep = release_subset(scale, RELEASE_VIDEOS, np.random.default_rng(seed))
    rng = np.random.default_rng([seed, 40])
    videos = []
    for i in keep:
        action, view, subject, side = cells[int(i)]
        frames = int(np.clip(np.round(rng.lognormal(np.log(90.0), 0.45)), 40, 300))
        m = mo.bank_window(mo.SINGLE_ACTIONS[action % len(mo.SINGLE_ACTIONS)], frames, FPS, rng)
        orig_cam = np.tile([0.9, 0.9, 0.0, 0.1], (frames, 1)) + rng.normal(scale=0.005, size=(frames, 4))
        videos.append({"action": action, "view": view, "subject": subject, "side": side,
                       "pose": m.axis_angle[0].reshape(frames, 72), "joints3d": smpl_to_spin49(m.joints[0]),
                       "orig_cam": orig_cam})
    names = write_uestc_actor(root / "uestc", sorted_by_name(videos))
    total = sum(p.stat().st_size for p in (root / "uestc").rglob("*") if p.is_file())
    return {"folder": str(root / "uestc"), "videos": len(names), "bytes": total}
