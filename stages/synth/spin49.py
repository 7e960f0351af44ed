"""SMPL-24 joints placed as SPIN's 49 joints (UESTC's VIBE ``joints3d``): face and foot points
reuse the nearest SMPL joint, the head top sits above the head."""

from __future__ import annotations

import numpy as np

# SPIN-49 joint -> nearest SMPL-24 joint (by name; face and foot points reuse head and feet).
_SPIN_FROM_SMPL = {
    "Nose": 15, "Neck": 12, "RShoulder": 17, "RElbow": 19, "RWrist": 21, "LShoulder": 16, "LElbow": 18,
    "LWrist": 20, "MidHip": 0, "RHip": 2, "RKnee": 5, "RAnkle": 8, "LHip": 1, "LKnee": 4, "LAnkle": 7,
    "REye": 15, "LEye": 15, "REar": 15, "LEar": 15, "LBigToe": 10, "LSmallToe": 10, "LHeel": 7,
    "RBigToe": 11, "RSmallToe": 11, "RHeel": 8, "rankle": 8, "rknee": 5, "rhip": 2, "lhip": 1, "lknee": 4,
    "lankle": 7, "rwrist": 21, "relbow": 19, "rshoulder": 17, "lshoulder": 16, "lelbow": 18, "lwrist": 20,
    "neck(LSP)": 12, "headtop(LSP)": 15, "pelvis(MPII)": 0, "thorax(MPII)": 9, "spine(H36M)": 6,
    "jaw(H36M)": 15, "head(H36M)": 15, "nose": 15, "leye": 15, "reye": 15, "lear": 15, "rear": 15,
}
_HEAD_TOP = 0.1  # metres above the SMPL head joint for SPIN's head-top point


def smpl_to_spin49(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) SMPL joints -> (..., 49, 3) approximate SPIN-49 joints."""
    from schemas.skeletons import SPIN_49

    out = joints[..., [_SPIN_FROM_SMPL[name] for name in SPIN_49.names], :].copy()
    top = SPIN_49.names.index("headtop(LSP)")
    out[..., top, 1] += _HEAD_TOP
    return out
