"""Joint positions back from HumanML3D 263-d features (humanml3d_t2mgpt.md §3.3).

:func:`recover_root_rot_pos` and :func:`recover_from_ric` follow the reference's
``recover_root_rot_pos`` / ``recover_from_ric`` (what built ``new_joints/``) in its float32
arithmetic: the same operations in the same order, with the cumulative sums accumulated in float64
and rounded per element, as torch's CPU ``cumsum`` does for float32. On the shipped sample
``new_joint_vecs/012314.npy`` this reproduces ``new_joints/012314.npy`` to within 1 float32 ulp.
Features may be (T, D) or batched (..., T, D).
"""

from __future__ import annotations

import numpy as np

_F32 = np.float32


def _features(features, joints_num: int) -> np.ndarray:
    data = np.asarray(features)
    need = 4 + 3 * (joints_num - 1)
    if data.ndim < 2 or data.shape[-1] < need:
        raise ValueError(f"hml263 recover: expected features (..., T, >= {need}) for "
                         f"{joints_num} joints, got shape {data.shape}")
    if data.dtype.kind not in "fiu":
        raise TypeError(f"hml263 recover: expected a float array, got dtype {data.dtype}")
    return data.astype(_F32, copy=False)


def _cumsum32(x: np.ndarray, axis: int) -> np.ndarray:
    return np.cumsum(x, axis=axis, dtype=np.float64).astype(_F32)


def _qrot_inverse_yaw(c: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The reference ``qrot(qinv(q), v)`` for q = (c, 0, s, 0), in float32: v + 2 (w uv + uuv)
    with uv = q.xyz x v, uuv = q.xyz x uv and q.xyz = (0, -s, 0); the terms with a zero factor
    are exactly zero, so only these products remain (the same roundings as the reference's)."""
    qy = -s
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    uvx, uvz = qy * vz, -(qy * vx)
    uuvx, uuvz = qy * uvz, -(qy * uvx)
    two = _F32(2)
    return np.stack([vx + two * (c * uvx + uuvx), vy, vz + two * (c * uvz + uuvz)], axis=-1)


def recover_root_rot_pos(features) -> tuple[np.ndarray, np.ndarray]:
    """Root yaw quaternions (..., T, 4) (w, x, y, z), world -> facing, and root positions
    (..., T, 3), both float32: the half-angle is the running sum of dim 0 over earlier rows, the
    XZ position the running sum of dims 1:3 turned back by it, y is dim 3."""
    data = _features(features, 1)
    angle = np.zeros(data.shape[:-1], dtype=_F32)
    angle[..., 1:] = data[..., :-1, 0]
    angle = _cumsum32(angle, -1)
    c, s = np.cos(angle), np.sin(angle)
    quat = np.zeros(data.shape[:-1] + (4,), dtype=_F32)
    quat[..., 0], quat[..., 2] = c, s
    step = np.zeros(data.shape[:-1] + (3,), dtype=_F32)
    step[..., 1:, 0], step[..., 1:, 2] = data[..., :-1, 1], data[..., :-1, 2]
    pos = _cumsum32(_qrot_inverse_yaw(c, s, step), -2)
    pos[..., 1] = data[..., 3]
    return quat, pos


def recover_from_ric(features, joints_num: int = 22) -> np.ndarray:
    """Joint positions (..., T, joints_num, 3) float32 from the root features and the RIC block
    (dims 4 : 4 + 3 (joints_num - 1)), as the reference builds ``new_joints/``. Exact inverse of
    the compat encoding's global positions (frames 0..T-1 of T + 1) while no quirk-5 sign flip
    occurred; with mode "fixed" the result is the same motion turned by the frame-0 root yaw."""
    data = _features(features, joints_num)
    quat, pos = recover_root_rot_pos(data)
    ric = data[..., 4:4 + 3 * (joints_num - 1)].reshape(data.shape[:-1] + (joints_num - 1, 3))
    joints = _qrot_inverse_yaw(quat[..., None, 0], quat[..., None, 2], ric)
    joints[..., 0] += pos[..., None, 0]
    joints[..., 2] += pos[..., None, 2]
    return np.concatenate([pos[..., None, :], joints], axis=-2)


def recover_all_frames(features, joints_num: int = 22) -> np.ndarray:
    """:func:`recover_from_ric` plus the clip's last frame (..., T + 1, J, 3), which the reference
    drops: frame T = frame T-1 + the last row's local velocities (dims 4 + 9 (J - 1) onwards)
    turned back by that row's root yaw. Our addition, for round trips; float32."""
    data = _features(features, joints_num)
    first = 4 + 9 * (joints_num - 1)
    if data.shape[-1] < first + 3 * joints_num:
        raise ValueError(f"hml263 recover: need {first + 3 * joints_num} dims for the local "
                         f"velocities, got {data.shape[-1]}")
    quat, _ = recover_root_rot_pos(data)
    joints = recover_from_ric(data, joints_num)
    vel = data[..., -1, first:first + 3 * joints_num].reshape(data.shape[:-2] + (joints_num, 3))
    step = _qrot_inverse_yaw(quat[..., -1, None, 0], quat[..., -1, None, 2], vel)
    return np.concatenate([joints, (joints[..., -1, :, :] + step)[..., None, :, :]], axis=-3)
