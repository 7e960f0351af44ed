"""Global trajectory for the ExPose frames: body root and wrists from the Kinect skeletons (NTU) or
from the HumanAct12 SMPL joints (models_dsag_umcvae.md §1.2).

ExPose gives poses without a usable global translation; DSAG takes the root trajectory from the
Kinect skeleton instead: SpineBase (Kinect joint 0) of each body, in **absolute** camera
coordinates (metres, not relative to the first frame), at the frame ids ExPose was run on (every
``stride``-th video frame; video and skeleton frames correspond 1:1 by index, both 30 fps).

Outputs are person-major, like ``ClipRecord.joints``: ``root`` (P, F, 3), ``wrists`` (P, F, 2, 3)
in the order [left, right], ``valid`` (P, F). Absent bodies hold NaN and ``valid`` False.

Frame ids past the end of the source: ``out_of_range="error"`` (default) raises a ``ValueError``
naming the count and the first such id; ``"nan"`` gives NaN/invalid rows there and reports the
count as ``out_of_range`` in the result.
"""

from __future__ import annotations

import numpy as np

KINECT_ROOT = 0  # SpineBase (sources.md §6.4)
KINECT_WRISTS = (6, 10)  # WristLeft, WristRight
SMPL_ROOT = 0  # pelvis (sources.md §6.1)
SMPL_WRISTS = (20, 21)  # L_Wrist, R_Wrist


def frame_index(frame_ids, length: int, *, out_of_range: str = "error",
                name: str = "") -> tuple[np.ndarray, np.ndarray]:
    """(F,) int64 indices into a source of ``length`` frames (clamped) and the (F,) mask of ids inside it.

    Negative ids are always an error; ids >= ``length`` are an error unless ``out_of_range="nan"``."""
    if out_of_range not in ("error", "nan"):
        raise ValueError(f"out_of_range must be 'error' or 'nan', got {out_of_range!r}")
    ids = np.asarray(frame_ids)
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"{name or 'frame_ids'}: expected a 1-D array of integer frame ids, got "
                         f"shape {ids.shape} dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    where = f"{name}: " if name else ""
    if (ids < 0).any():
        raise ValueError(f"{where}negative frame id {int(ids[ids < 0][0])}")
    inside = ids < length
    if out_of_range == "error" and not inside.all():
        raise ValueError(f"{where}{int((~inside).sum())} frame ids are past the source's {length} frames "
                         f"(first: {int(ids[~inside][0])}); pass out_of_range='nan' to keep them as NaN")
    return np.minimum(ids, max(length - 1, 0)), inside


def take_frames(arr: np.ndarray, frame_ids, *, out_of_range: str = "error", name: str = "") -> np.ndarray:
    """``arr`` (P, T, ...) at ``frame_ids`` -> (P, F, ...) float64, NaN at ids past T (``"nan"`` mode)."""
    arr = np.asarray(arr)
    index, inside = frame_index(frame_ids, arr.shape[1], out_of_range=out_of_range, name=name)
    if arr.shape[1] == 0:
        return np.full((arr.shape[0], len(index)) + arr.shape[2:], np.nan)
    out = arr[:, index].astype(np.float64)
    out[:, ~inside] = np.nan
    return out


def _trajectory(joints: np.ndarray, valid: np.ndarray, frame_ids, root: int, wrists: tuple[int, int],
                out_of_range: str, persons: int | None, name: str) -> dict[str, np.ndarray | int]:
    if joints.ndim != 4 or joints.shape[3] != 3 or valid.shape != joints.shape[:2]:
        raise ValueError(f"{name}: expected joints (P, T, J, 3) and valid (P, T), got {joints.shape} and {valid.shape}")
    P, T, J = joints.shape[:3]
    if J <= max(root, *wrists):
        raise ValueError(f"{name}: joints have {J} joints, need at least {max(root, *wrists) + 1}")
    index, inside = frame_index(frame_ids, T, out_of_range=out_of_range, name=name)
    if T:
        picked = joints[:, index][:, :, [root, *wrists]].astype(np.float64)  # (P, F, 3, 3)
        ok = np.asarray(valid, bool)[:, index] & inside[None]
    else:
        picked = np.full((P, len(index), 3, 3), np.nan)
        ok = np.zeros((P, len(index)), bool)
    ok &= np.isfinite(picked).all(axis=(2, 3))
    picked[~ok] = np.nan
    if persons is not None:
        if persons < P:
            raise ValueError(f"{name}: {P} bodies do not fit persons={persons}")
        picked = np.concatenate([picked, np.full((persons - P,) + picked.shape[1:], np.nan)])
        ok = np.concatenate([ok, np.zeros((persons - P, ok.shape[1]), bool)])
    return {"root": picked[:, :, 0], "wrists": picked[:, :, 1:3], "valid": ok,
            "frame_ids": np.asarray(frame_ids, np.int64),
            "out_of_range": int((~inside).sum())}


def kinect_trajectory(joints: np.ndarray, valid: np.ndarray, frame_ids, *, out_of_range: str = "error",
                      persons: int | None = None) -> dict[str, np.ndarray | int]:
    """Kinect root (SpineBase) and wrists (WristLeft, WristRight) of each body at ``frame_ids``.

    ``joints`` (P, T, 25, 3) camera-space metres and ``valid`` (P, T), as in the NTU clip record
    (``read_ntu(...).joints`` / ``.valid``). Returns ``root`` (P, F, 3), ``wrists`` (P, F, 2, 3)
    [left, right], ``valid`` (P, F), ``frame_ids`` (F,), ``out_of_range`` (count); with ``persons``
    the body axis is padded with absent bodies to that size (DSAG always has 2)."""
    return _trajectory(np.asarray(joints), np.asarray(valid), frame_ids, KINECT_ROOT, KINECT_WRISTS,
                       out_of_range, persons, "kinect_trajectory")


def humanact12_root(joints: np.ndarray, frame_ids, *, out_of_range: str = "error") -> dict[str, np.ndarray | int]:
    """HumanAct12-Xpose: SMPL pelvis (joint 0) and wrists (20 left, 21 right) at ``frame_ids``.

    ``joints`` is (T, 24, 3) (one person, as the HumanAct12 readers give it) or (P, T, 24, 3),
    in the source's own frame and units (``stages.readers.humanact12``). Rows with a non-finite
    joint are invalid. Same outputs as ``kinect_trajectory``."""
    joints = np.asarray(joints)
    if joints.ndim == 3:
        joints = joints[None]
    if joints.ndim != 4:
        raise ValueError(f"humanact12_root: expected joints (T, 24, 3) or (P, T, 24, 3), got {joints.shape}")
    valid = np.isfinite(joints).all(axis=(2, 3))
    return _trajectory(joints, valid, frame_ids, SMPL_ROOT, SMPL_WRISTS, out_of_range, None, "humanact12_root")
