"""Writers of HumanAct12's native layouts from given arrays (the motion itself comes from elsewhere).

* ``write_raw_folder``: the raw Action2Motion release, a flat folder of
  ``P{pp}G{gg}R{rr}F{ffff}T{tttt}A{aaaa}.npy`` files, each a (T, 24, 3) array
  (sources.md §2.1). The dtype defaults to float64: ACTOR's preprocessing checks the arrays against
  float64 SMPL fits to within 1e-10, which a float32 file could not meet [I].
* ``write_actor_pickle``: ACTOR's ``HumanAct12Poses/humanact12poses.pkl``, a plain dict
  ``{"poses": [(T, 72) float64], "oldposes": [], "joints3D": [(T, 24, 3)], "y": [int 0-11]}`` in
  the key order ACTOR's ``humanact12_process.py`` builds it, pickled with protocol 4 (Python 3.8+'s
  default) unless told otherwise.

Every name written is checked with the reader's own parser, so a writer can never produce a name
the reader refuses.
"""

from __future__ import annotations

import os
import pickle
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from stages.readers.humanact12 import NUM_JOINTS, parse_name


def action_code(action: int | str) -> str:
    """402, "402", "0402" or "A0402" -> "0402"."""
    text = str(action).strip()
    if text[:1] in ("A", "a"):
        text = text[1:]
    if not text.isdigit():
        raise ValueError(f"HumanAct12 action code must be digits (e.g. 402 or 'A0402'), got {action!r}")
    return f"{int(text):04d}"


def raw_file_name(performer: int, group: int, repetition: int, start_frame: int, end_frame: int,
                  action: int | str) -> str:
    """The raw file name for these fields, e.g. (11, 1, 2, 1812, 1847, 402) -> P11G01R02F1812T1847A0402.npy.

    Raises ``ValueError`` (via the reader's parser) when a field is out of range or too wide."""
    for what, value, width in (("performer", performer, 2), ("group", group, 2), ("repetition", repetition, 2),
                               ("start_frame", start_frame, 4), ("end_frame", end_frame, 4)):
        if int(value) < 0 or len(str(int(value))) > width:
            raise ValueError(f"HumanAct12 {what} {value!r} does not fit {width} digits")
    name = (f"P{int(performer):02d}G{int(group):02d}R{int(repetition):02d}F{int(start_frame):04d}"
            f"T{int(end_frame):04d}A{action_code(action)}.npy")
    parse_name(name)
    return name


def write_raw_clip(folder: str | os.PathLike, joints: np.ndarray, performer: int, group: int, repetition: int,
                   action: int | str, start_frame: int = 0, end_frame: int | None = None,
                   dtype: Any = np.float64) -> str:
    """Write one (T, 24, 3) clip; ``end_frame`` defaults to ``start_frame + T - 1`` (a smaller array
    than the F..T range is allowed, as in the real data). Returns the file name."""
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] == 0:
        raise ValueError(f"HumanAct12 joints must be (T, {NUM_JOINTS}, 3) with T >= 1, got {joints.shape}")
    if end_frame is None:
        end_frame = start_frame + joints.shape[0] - 1
    name = raw_file_name(performer, group, repetition, start_frame, end_frame, action)
    os.makedirs(folder, exist_ok=True)
    np.save(os.path.join(folder, name), joints.astype(dtype), allow_pickle=False)
    return name


def write_raw_folder(folder: str | os.PathLike, clips: Iterable[Mapping[str, Any]],
                     dtype: Any = np.float64) -> list[str]:
    """Write the raw folder. Each clip is a mapping with ``joints`` (T, 24, 3), ``performer``,
    ``group``, ``repetition``, ``action`` (fine code) and optional ``start_frame``/``end_frame``.
    Two clips with the same name are an error. Returns the names in the order written."""
    names: list[str] = []
    seen: set[str] = set()
    for i, clip in enumerate(clips):
        fields = {k: clip[k] for k in ("performer", "group", "repetition", "action")}
        start = int(clip.get("start_frame", 0))
        end = clip.get("end_frame")
        frames = np.asarray(clip["joints"]).shape[0]
        end = start + frames - 1 if end is None else int(end)
        name = raw_file_name(start_frame=start, end_frame=end, **fields)
        if name in seen:
            raise ValueError(f"clip {i}: file name {name} is already used by another clip")
        seen.add(name)
        names.append(write_raw_clip(folder, clip["joints"], start_frame=start, end_frame=end, dtype=dtype, **fields))
    return names


def write_actor_pickle(path: str | os.PathLike, poses: Sequence[np.ndarray], joints3d: Sequence[np.ndarray],
                       y: Sequence[int], protocol: int = 4) -> None:
    """Write ``humanact12poses.pkl``: ``poses`` (T, 72) axis-angle, ``joints3D`` (T, 24, 3), ``y``
    coarse class - 1 (0-11), plus ACTOR's empty ``oldposes`` list. Arrays are written as float64
    (ACTOR builds them from text with ``np.asarray``/``np.load``)."""
    if not len(poses) == len(joints3d) == len(y):
        raise ValueError(f"poses, joints3D and y differ in length: {len(poses)}, {len(joints3d)}, {len(y)}")
    out: dict[str, list[Any]] = {"poses": [], "oldposes": [], "joints3D": [], "y": []}
    for i, (pose, joints, label) in enumerate(zip(poses, joints3d, y)):
        pose = np.asarray(pose, dtype=np.float64)
        joints = np.asarray(joints, dtype=np.float64)
        if pose.ndim == 3 and pose.shape[1:] == (NUM_JOINTS, 3):
            pose = pose.reshape(pose.shape[0], 3 * NUM_JOINTS)
        if pose.ndim != 2 or pose.shape[1] != 3 * NUM_JOINTS:
            raise ValueError(f"entry {i}: poses must be (T, 72) or (T, 24, 3), got {pose.shape}")
        if joints.shape != (pose.shape[0], NUM_JOINTS, 3):
            raise ValueError(f"entry {i}: joints3D must be ({pose.shape[0]}, {NUM_JOINTS}, 3), got {joints.shape}")
        if isinstance(label, bool) or int(label) != label or not 0 <= int(label) < 12:
            raise ValueError(f"entry {i}: y must be an int 0-11, got {label!r}")
        out["poses"].append(pose)
        out["joints3D"].append(joints)
        out["y"].append(int(label))
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(out, f, protocol=protocol)
