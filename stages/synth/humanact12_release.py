"""Release-shaped synthetic HumanAct12 (``motionpipe synth --scale F --sources humanact12``).

* **Clips**: the release's 1,191 clips with its exact fine-class counts (sources.md §2.1 [V]); a
  seeded random ``round(F * 1191)`` of them is written, so each class keeps its share.
* **Names**: ``P{pp}G{gg}R{rr}F{ffff}T{tttt}A{aaaa}.npy`` with performers 1-12, groups 1-3,
  repetitions 1-4 and start frames that grow per (performer, group, repetition), so every name is
  unique. As in the release, a name's frame range may be a little longer than its array (the
  release's ranges add up to 92,172 frames for 90,099 poses [V]).
* **Lengths** [I]: log-normal, median 70 frames, clipped to 20-300 (the release's mean is 75.6).
* **Content**: a window of a procedural motion of the coarse class's nearest kind
  (``motion.bank_window``); the raw folder
  and ACTOR's ``humanact12poses.pkl`` hold the same clips (as in ``synth --clips``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo
from stages.synth.release_scale import release_subset

RELEASE_CLIPS = 1191
# Fine-class counts of the 1,191 release names (sources.md §2.1 [V]).
FINE_COUNTS = {101: 25, 102: 49, 103: 43, 104: 26, 105: 24, 106: 24, 107: 24, 201: 47, 301: 50, 401: 54,
               402: 40, 501: 27, 502: 43, 503: 11, 504: 3, 505: 4, 601: 45, 602: 45, 603: 47, 604: 43,
               605: 38, 701: 54, 801: 33, 802: 25, 803: 19, 901: 56, 1001: 28, 1002: 33, 1101: 26,
               1102: 39, 1103: 41, 1104: 34, 1201: 53, 1202: 38}
# Coarse class (1-12: warm_up, walk, run, jump, drink, lift_dumbbell, sit, eat, steering wheel,
# phone, boxing, throw) -> the procedural kind that moves most like it.
KIND = {1: "arm_raise", 2: "walk", 3: "walk", 4: "jump", 5: "wave", 6: "arm_raise", 7: "sit", 8: "wave",
        9: "wave", 10: "wave", 11: "throw", 12: "throw"}


def chosen_actions(scale: float, seed: int) -> list[int]:
    """The fine action code of every clip written at fraction ``scale`` (release order kept)."""
    release = [code for code, count in FINE_COUNTS.items() for _ in range(count)]
    return [release[i] for i in release_subset(scale, RELEASE_CLIPS, np.random.default_rng(seed))]


def synth_humanact12_release(root: Path, scale: float, seed: int = 0) -> dict[str, Any]:
    """``root/humanact12`` (raw .npy files) and ``root/HumanAct12Poses/humanact12poses.pkl``."""
    from stages.readers.humanact12 import FPS
    from stages.synth.humanact12_writer import write_actor_pickle, write_raw_folder

    rng = np.random.default_rng([seed, 12])
    clips, poses, joints3d, ys = [], [], [], []
    next_start: dict[tuple[int, int, int], int] = {}
    for i, fine in enumerate(chosen_actions(scale, seed)):
        frames = int(np.clip(np.round(rng.lognormal(np.log(70.0), 0.45)), 20, 300))
        m = mo.bank_window(KIND[fine // 100], frames, FPS, rng)
        key = (1 + i % 12, 1 + (i // 12) % 3, 1 + (i // 36) % 4)
        start = next_start.get(key, int(rng.integers(0, 200)))
        end = start + frames - 1 + int(rng.geometric(0.6) - 1)  # the name may span a few more frames
        next_start[key] = end + 1 + int(rng.integers(5, 60))
        joints = m.joints[0].astype(np.float64)
        clips.append({"joints": joints, "performer": key[0], "group": key[1], "repetition": key[2],
                      "action": fine, "start_frame": start, "end_frame": end})
        poses.append(m.axis_angle[0].reshape(frames, 72))
        joints3d.append(joints)
        ys.append(fine // 100 - 1)
    names = write_raw_folder(root / "humanact12", clips)
    write_actor_pickle(root / "HumanAct12Poses" / "humanact12poses.pkl", poses, joints3d, ys)
    total = sum((root / "humanact12" / n).stat().st_size for n in names)
    total += (root / "HumanAct12Poses" / "humanact12poses.pkl").stat().st_size
    return {"folder": str(root / "humanact12"), "files": len(names), "bytes": total}
