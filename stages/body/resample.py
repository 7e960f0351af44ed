"""Frame-rate conversion of joint positions by linear interpolation in time.

HumanML3D's own rule (every ``int(fps / 20)``-th frame) gives 20.8 fps for 250 fps sources and
30 fps for 59.99 fps ones (humanml3d_t2mgpt.md §2.1); :func:`resample_linear` gives exactly the
target rate instead.
"""

from __future__ import annotations

import numpy as np


def resample_times(frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Source-frame positions (fractional) of the output frames: 0, r, 2r, ... within the clip."""
    if frames < 1:
        raise ValueError("resample: the clip has no frames")
    if not (fps_in > 0 and fps_out > 0):
        raise ValueError(f"resample: frame rates must be positive, got {fps_in} -> {fps_out}")
    step = fps_in / fps_out
    count = int(np.floor((frames - 1) / step + 1e-9)) + 1
    return np.arange(count) * step


def resample_linear(values: np.ndarray, fps_in: float, fps_out: float, axis: int = 0) -> np.ndarray:
    """``values`` sampled at ``fps_in`` along ``axis`` -> sampled at ``fps_out`` (linear in time;
    the first frame is kept, the last output frame is the last one inside the clip)."""
    values = np.asarray(values, dtype=np.float64)
    moved = np.moveaxis(values, axis, 0)
    t = resample_times(moved.shape[0], fps_in, fps_out)
    lo = np.minimum(np.floor(t).astype(np.int64), moved.shape[0] - 1)
    hi = np.minimum(lo + 1, moved.shape[0] - 1)
    w = (t - lo).reshape((-1,) + (1,) * (moved.ndim - 1))
    out = moved[lo] * (1.0 - w) + moved[hi] * w
    return np.moveaxis(out, 0, axis)
