"""Synthetic NTU RGB+D: procedural motion (``stages.synth.motion``) as Kinect v2 ``.skeleton`` files.

SMPL-24 joints become Kinect-25 joints by name (hand tips and thumbs extend the hand), placed in
Kinect camera space 3.2 m in front of the sensor, facing it. With ``quirks`` the files include
what the real release has (sources.md §1.4): LF and CRLF files, leading frames with no body, a
spurious noise body, NaN and all-zero joint lines, and one truncated file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo

# NTU-120 action ids (1-based, official README) for the procedural actions.
NTU_ACTION = {"walk": 42, "jump": 27, "sit": 8, "throw": 7, "arm_raise": 22, "wave": 23, "approach_handshake": 58}
# Kinect-25 joint -> SMPL-24 joint (sources.md §6.4 and §6.1 names); 21-24 are derived below.
_KINECT_FROM_SMPL = (0, 6, 12, 15, 16, 18, 20, 22, 17, 19, 21, 23, 1, 4, 7, 10, 2, 5, 8, 11, 9)
_CAMERA_DISTANCE = 3.2  # metres from the sensor to the first person's pelvis
_SENSOR_HEIGHT = 0.9  # metres above the floor
BODY_ID = 72057594037931000


def smpl_to_kinect25(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) SMPL joints (y up, +z forward) -> (..., 25, 3) Kinect camera space."""
    out = np.empty((*joints.shape[:-2], 25, 3))
    out[..., :21, :] = joints[..., _KINECT_FROM_SMPL, :]
    for tip, thumb, hand, wrist in ((21, 22, 22, 20), (23, 24, 23, 21)):
        direction = joints[..., hand, :] - joints[..., wrist, :]
        out[..., tip, :] = joints[..., hand, :] + 0.8 * direction
        out[..., thumb, :] = joints[..., hand, :] + 0.4 * direction + np.array([0.0, 0.0, 0.03])
    # Facing the sensor: turn 180 degrees about y, then put the pelvis _CAMERA_DISTANCE away.
    out[..., 0] *= -1
    out[..., 2] *= -1
    out[..., 1] -= _SENSOR_HEIGHT
    out[..., 2] += _CAMERA_DISTANCE
    return np.round(out, 4)  # 0.1 mm: the written text reads back as the same float32


def _quirks(i: int, frames: int, people: int, rng: np.random.Generator) -> dict[str, Any]:
    """The quirk set of clip ``i`` (cycled so every quirk appears in a dozen clips)."""
    kind = i % 6
    if kind == 0:
        return {"crlf": False}
    if kind == 1:
        return {"empty_frames": range(min(5, frames - 1))}
    if kind == 2 and people == 1:
        return {"spurious_frames": range(frames)}
    if kind == 3:
        return {"nan_rows": [(f, 0, int(rng.integers(25))) for f in range(2, frames, 7)]}
    if kind == 4:
        return {"zero_rows": [(f, 0, j) for f in range(3, frames, 11) for j in range(25)]}
    return {}


def synth_ntu(root: Path, n_clips: int, seed: int, quirks: bool = False) -> dict[str, Any]:
    """``n_clips`` files under ``root/ntu``; with ``quirks``, the last file is truncated."""
    from stages.synth.ntu_writer import SynthBody, write_skeleton_file

    rng = np.random.default_rng(seed)
    folder = root / "ntu"
    names = []
    actions = tuple(NTU_ACTION)
    for i in range(n_clips):
        action = actions[i % len(actions)]
        frames = int(rng.integers(60, 121))
        m = mo.generate(action, frames, fps=30.0, seed=int(rng.integers(2**31)))
        xyz = smpl_to_kinect25(m.joints.astype(np.float64))
        bodies = [[SynthBody(body_id=BODY_ID + 17 * p, xyz=xyz[p, f]) for p in range(xyz.shape[0])]
                  for f in range(frames)]
        a = NTU_ACTION[action]
        name = f"S{1 + i % 17:03d}C{1 + i % 3:03d}P{1 + i % 40:03d}R{1 + i % 2:03d}A{a:03d}.skeleton"
        options = _quirks(i, frames, xyz.shape[0], rng) if quirks else {}
        crlf = options.pop("crlf", True)
        if quirks and i == n_clips - 1 and n_clips > 1:
            options["truncate_at"] = 1000 + int(rng.integers(1000))
        write_skeleton_file(folder / name, bodies, crlf=crlf, **options)
        names.append(name)
    return {"folder": str(folder), "files": len(names), "truncated": names[-1] if quirks and n_clips > 1 else None}
