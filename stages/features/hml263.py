"""HumanML3D's 263-d motion features (``new_joint_vecs``), vectorised over frames and clips.

The reference is ``process_file(joints, 0.002)`` of ``motion_representation.ipynb``
(EricGuo5513/HumanML3D, commit 9176e8fb; research notes ``humanml3d_t2mgpt.md`` §3, step numbers
below are its table 3.1). Input: one clip (T, 22, 3) in the HumanML3D ``joints/`` frame (metres,
y up, the body's left at +x, rest pose facing +z, 20 fps). Output: (T - 1, 263) float32; row t
uses frames t and t + 1. Everything is computed in float64; the reference works in float32, and
on its oracle the two agree to 1.3e-6 (1.4e-5 on the 6D rotations, contacts identical).

Modes (``mode=``):

* ``"compat"`` reproduces the reference, quirks included: the IK facing vector with the hip term
  reversed (quirk 1), the root rotation forced to identity at frame 0 (quirk 2), every kinematic
  chain's first link taken relative to the root rotation (quirk 3), 6D = first two matrix columns
  (quirk 4), root angular velocity = arcsin(y) of the relative root quaternion without a
  hemisphere fix (quirk 5), velocity-only foot contacts (quirk 9). Use it with anything trained
  on the released data (evaluators, pretrained models, ``Mean.npy``/``Std.npy``).
* ``"fixed"`` corrects quirks 1, 2 and 5 and nothing else. It can only move the dims
  :data:`FIX_SENSITIVE_DIMS` (see :func:`dims_changed_by` for each fix).

Not reproduced: the reference's ``torch.cross`` without ``dim`` (quirk 8) crosses over time when a
clip has exactly T = 3 frames; here T = 3 is computed like any other length. T < 2 is a
``ValueError`` (the reference fails with a reshape error), and so are NaN/inf input and a bone of
zero length (the message names the clip, frame and bone). Where the reference divides 0 by 0
(NaN features), a facing or a bone exactly opposite +z / its raw axis, a half turn is used
(about +y, or +x for a vertical axis). Retargeting uses the verified closed form of
``uniform_skeleton`` (§3.1 step 1) instead of its IK + FK.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.features.hml263_recover import (recover_all_frames, recover_from_ric,  # noqa: F401
                                            recover_root_rot_pos)

__all__ = [
    "JOINTS", "PARENTS", "KINEMATIC_CHAIN", "RAW_OFFSETS", "TARGET_BONE_LENGTHS", "FACE_JOINTS",
    "FOOT_LEFT", "FOOT_RIGHT", "LEG_BONES", "FEET_THRESHOLD", "FACING_SIGMA", "FACING_TRUNCATE",
    "FEATURE_DIM", "LAYOUT", "Fixes", "MODES", "FIX_SENSITIVE_DIMS", "dims_changed_by",
    "hml263_features", "hml263_features_batch", "recover_root_rot_pos", "recover_from_ric",
    "recover_all_frames",
]

# --- constants (humanml3d_t2mgpt.md §1.1 and §3, from EricGuo5513/HumanML3D paramUtil.py and the
# notebook's __main__ globals; schemas.skeletons.T2M_22 holds the same tree) ------------------------
JOINTS = 22
# t2m_kinematic_chain: right leg, left leg, spine/head, right arm, left arm.
KINEMATIC_CHAIN = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21),
                   (9, 13, 16, 18, 20))
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
# t2m_raw_offsets: the unit axis of each bone in the zero-rotation pose (IK reference directions).
RAW_OFFSETS = ((0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, -1, 0), (0, 1, 0),
               (0, -1, 0), (0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0),
               (-1, 0, 0), (0, 0, 1), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0),
               (0, -1, 0))
# Bone lengths (m) of the target skeleton (sample 000021), joint j = bone parent(j) -> j; the float32
# values of the oracle's tgt_offsets.npy, measured on the shipped new_joints/012314.npy
# (humanml3d_t2mgpt.md §1.1 table; oracle README "Target skeleton").
TARGET_BONE_LENGTHS = tuple(float(np.float32(x)) for x in (
    "0", "0.10307395", "0.10988335", "0.13156825", "0.39362314", "0.39018813", "0.14319026",
    "0.43243298", "0.42564332", "0.057364706", "0.14338174", "0.14941867", "0.21936", "0.13748683",
    "0.14338283", "0.10303927", "0.13161398", "0.122984305", "0.25683984", "0.26309186",
    "0.26601186", "0.2698763"))
FACE_JOINTS = (2, 1, 17, 16)  # face_joint_indx: r_hip, l_hip, r_shoulder, l_shoulder
FOOT_LEFT = (7, 10)  # fid_l: left ankle, left toe
FOOT_RIGHT = (8, 11)  # fid_r
LEG_BONES = (5, 8)  # l_idx1, l_idx2: the bones ending at the right knee and the right ankle
FEET_THRESHOLD = 0.002  # squared displacement per frame, m^2 (process_file's feet_thre)
FACING_SIGMA = 20.0  # scipy gaussian_filter1d(sigma=20, mode="nearest"), default truncate 4.0
FACING_TRUNCATE = 4.0

FEATURE_DIM = 4 + 3 * (JOINTS - 1) + 6 * (JOINTS - 1) + 3 * JOINTS + 4  # 263 (§3.2)
LAYOUT = {
    "root_angular_velocity": slice(0, 1),  # half-angle about y, rad/frame, t -> t+1
    "root_linear_velocity": slice(1, 3),  # (x, z) in the facing frame of t+1, m/frame
    "root_height": slice(3, 4),  # y of the root at t, m above the floor
    "ric": slice(4, 67),  # joints 1..21 at t, root-XZ-relative, in the facing frame of t
    "rot6d": slice(67, 193),  # joints 1..21, first two columns of the IK local rotation
    "local_velocity": slice(193, 259),  # joints 0..21, (P[t+1] - P[t]) in the facing frame of t
    "foot_contact": slice(259, 263),  # joints 7, 10, 8, 11: squared displacement < 0.002
}

_BONE_PARENT = np.array(PARENTS[1:])  # parent of joint j = index j - 1
_TARGET = np.array(TARGET_BONE_LENGTHS)
_TARGET_LEG = _TARGET[LEG_BONES[0]] + _TARGET[LEG_BONES[1]]
_AXIS = np.array(RAW_OFFSETS[1:], dtype=np.float64).T[:, :, None]  # (3, 21, 1)
# Quirk 3: the first link of every chain (also the arm chains starting at spine3) is taken
# relative to the root rotation; every other joint relative to its parent's IK rotation.
_FIRST_LINKS = np.array(sorted(chain[1] for chain in KINEMATIC_CHAIN))  # 1, 2, 3, 13, 14
_OTHER_LINKS = np.array([j for j in range(1, JOINTS) if j not in _FIRST_LINKS])
_CONTACT_JOINTS = np.array(FOOT_LEFT + FOOT_RIGHT)
# The swing used when a bone points exactly against its raw axis (our choice; undefined in the
# reference): 180 degrees about +y for the horizontal axes (the limit of an upright body turning
# to face -z), about +x for the vertical ones. Quaternions (w, x, y, z) per joint 1..21.
_HALF_TURN = np.array([(0.0, 0.0, 1.0, 0.0) if axis[1] == 0 else (0.0, 1.0, 0.0, 0.0)
                       for axis in RAW_OFFSETS[1:]]).T


@dataclass(frozen=True)
class Fixes:
    """Which reference quirks to correct (all False = the reference)."""

    hip_order: bool = False  # quirk 1: IK facing uses (r_hip - l_hip), like the frame-0 alignment
    frame0_root: bool = False  # quirk 2: frame 0 keeps its own (smoothed) root rotation
    arcsin_sign: bool = False  # quirk 5: relative root quaternion taken with w >= 0 before arcsin


MODES = {"compat": Fixes(), "fixed": Fixes(hip_order=True, frame0_root=True, arcsin_sign=True)}


def _yaw_dependent_dims(include_root_velocity: bool) -> np.ndarray:
    """The dims that use the IK root rotation: dim 0, optionally 1:3, the x and z of ric and local
    velocities, and the x/z rows (6D offsets 0, 2, 3, 5) of the first links' rotations."""
    dims = [0] + ([1, 2] if include_root_velocity else [])
    dims += [4 + 3 * (j - 1) + c for j in range(1, JOINTS) for c in (0, 2)]
    dims += [67 + 6 * (j - 1) + k for j in _FIRST_LINKS for k in (0, 2, 3, 5)]
    dims += [193 + 3 * j + c for j in range(JOINTS) for c in (0, 2)]
    return np.array(sorted(dims))


def dims_changed_by(fixes: Fixes | str) -> np.ndarray:
    """Sorted feature dims that ``fixes`` can change relative to ``"compat"`` (all other dims are
    bit-identical): quirk 1 -> the yaw-dependent dims on every row; quirk 2 -> the same minus the
    root linear velocity (it uses frame t + 1), on row 0 only; quirk 5 -> dim 0, on the rows whose
    relative root quaternion has w < 0, where it flips the sign."""
    fixes = _fixes(fixes)
    dims: set[int] = set()
    if fixes.hip_order:
        dims.update(_yaw_dependent_dims(True).tolist())
    if fixes.frame0_root:
        dims.update(_yaw_dependent_dims(False).tolist())
    if fixes.arcsin_sign:
        dims.add(0)
    return np.array(sorted(dims), dtype=np.int64)


FIX_SENSITIVE_DIMS = _yaw_dependent_dims(True)  # 109 dims; == dims_changed_by("fixed")
FIX_SENSITIVE_DIMS.setflags(write=False)


def _fixes(mode: Fixes | str) -> Fixes:
    if isinstance(mode, Fixes):
        return mode
    try:
        return MODES[mode]
    except (KeyError, TypeError):
        raise ValueError(f"mode must be one of {sorted(MODES)} or a Fixes, got {mode!r}") from None


# --- public API ------------------------------------------------------------------------------------

def hml263_features(joints, mode: Fixes | str = "compat", return_intermediates: bool = False):
    """263-d features of one clip (T, 22, 3) -> (T - 1, 263) float32.

    With ``return_intermediates`` also a dict of float64 arrays: ``retargeted`` (T, 22, 3, after
    the uniform skeleton), ``global_positions`` (T, 22, 3, on the floor, frame-0 root at the XZ
    origin, frame 0 facing +z), ``ric_positions`` (T, 22, 3), ``l_velocity`` (T - 1, 2) and
    ``root_rotation`` (T, 4): the IK root quaternions (w, x, y, z), world -> facing.
    """
    features, extras = _extract([joints], _fixes(mode), return_intermediates, single=True)
    return (features[0], extras[0]) if return_intermediates else features[0]


def hml263_features_batch(clips, mode: Fixes | str = "compat") -> list[np.ndarray]:
    """:func:`hml263_features` of each clip (T_i, 22, 3), vectorised over all frames of groups of
    clips (about 1,024 frames a group, which keeps the working set in cache: 1.5x faster than one
    group for 64 x 120 frames); bit-identical to the single-clip results. Each result is a view
    into its group's (frames - 1, 263) array."""
    clips = list(clips)
    if not clips:
        return []
    return _extract(clips, _fixes(mode), False, single=False)[0]


# --- implementation --------------------------------------------------------------------------------

class _Frames:
    """Frame bookkeeping for clips concatenated along the last axis."""

    def __init__(self, lengths: list[int], single: bool, first: int = 0):
        self.first = first  # index of the first clip, for messages
        self.lengths = np.array(lengths, dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        self.total = int(self.lengths.sum())
        self.clip = np.repeat(np.arange(len(lengths)), self.lengths)
        self.single = single

    def where(self, frame: int) -> str:
        clip = int(self.clip[frame])
        at = f"frame {frame - int(self.starts[clip])}"
        return at if self.single else f"clip {clip + self.first}: {at}"

    def require_positive(self, values: np.ndarray, what, frames: np.ndarray | None = None) -> None:
        """ValueError naming the first frame where ``values`` is not > 0. The last axis of
        ``values`` is the frame (or indexes ``frames``); ``what(index)`` says why."""
        bad = ~(values > 0)
        if bad.any():
            column = int(np.argmax(bad.reshape(-1, bad.shape[-1]).any(axis=0)))  # earliest frame
            row = int(np.argmax(bad.reshape(-1, bad.shape[-1])[:, column]))
            index = np.unravel_index(row, bad.shape[:-1]) + (column,)
            frame = column if frames is None else int(frames[column])
            raise ValueError(f"hml263: {self.where(frame)}: {what(index)}")


def _checked(joints, index: int, single: bool) -> np.ndarray:
    where = "hml263" if single else f"hml263: clip {index}"
    a = np.asarray(joints)
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{where}: expected a float array, got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[1:] != (JOINTS, 3):
        raise ValueError(f"{where}: expected joints of shape (T, {JOINTS}, 3), got {a.shape}")
    if a.shape[0] < 2:
        raise ValueError(f"{where}: needs at least 2 frames, got {a.shape[0]}")
    if not np.isfinite(a).all():
        raise ValueError(f"{where}: contains NaN or infinite values")
    return a


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _retarget(P: np.ndarray, fr: _Frames) -> np.ndarray:
    """§3.1 step 1, closed form: bone directions kept, target lengths, root scaled by the
    right-leg ratio of frame 0 (about the world origin)."""
    bones = P[:, 1:] - P[:, _BONE_PARENT]  # (3, 21, N)
    length = _norm(bones)
    fr.require_positive(length, lambda i: f"bone {PARENTS[i[0] + 1]}->{i[0] + 1} has zero length")
    leg = length[LEG_BONES[0] - 1, fr.starts] + length[LEG_BONES[1] - 1, fr.starts]
    bones *= _TARGET[1:, None] / length
    out = np.empty_like(P)
    out[:, 0] = P[:, 0] * (_TARGET_LEG / leg)[fr.clip]
    for j in range(1, JOINTS):  # parents come before children
        np.add(out[:, PARENTS[j]], bones[:, j - 1], out=out[:, j])
    return out


def _facing(across: np.ndarray, fr: _Frames, what: str, frames=None) -> tuple[np.ndarray, np.ndarray]:
    """(x, z) of y x unit(across): the horizontal forward direction (not normalised)."""
    n = _norm(across)
    fr.require_positive(n, lambda i: f"{what}: the hip + shoulder across vector is zero", frames)
    return across[2] / n, -across[0] / n


def _floor_origin_face_z(R: np.ndarray, fr: _Frames) -> np.ndarray:
    """Steps 2-4: floor at y = 0, frame-0 root at the XZ origin, frame 0 facing +z."""
    G = np.empty_like(R)
    G[1] = R[1] - np.minimum.reduceat(R[1].min(axis=0), fr.starts)[fr.clip]
    x = R[0] - R[0, 0, fr.starts][fr.clip]
    z = R[2] - R[2, 0, fr.starts][fr.clip]
    r_hip, l_hip, r_sdr, l_sdr = FACE_JOINTS  # the correct order here
    s = fr.starts
    across = (R[:, r_hip, s] - R[:, l_hip, s]) + (R[:, r_sdr, s] - R[:, l_sdr, s])
    fx, fz = _facing(across, fr, "facing", s)
    n = np.sqrt(fx * fx + fz * fz)
    fr.require_positive(n, lambda i: "facing: the across vector is vertical", s)
    c, sn = (fz / n)[fr.clip], (fx / n)[fr.clip]  # rotation taking forward to +z
    G[0] = c * x - sn * z
    G[2] = sn * x + c * z
    return G


def _smooth(values: np.ndarray, fr: _Frames) -> np.ndarray:
    """Gaussian smoothing along frames within each clip (clips of one length in one call)."""
    from scipy.ndimage import gaussian_filter1d

    out = np.empty_like(values)
    for length in np.unique(fr.lengths):
        starts = fr.starts[fr.lengths == length]
        index = (starts[:, None] + np.arange(length)).ravel()
        block = values[:, index].reshape(len(values), len(starts), int(length))
        out[:, index] = gaussian_filter1d(block, FACING_SIGMA, axis=-1, mode="nearest",
                                          truncate=FACING_TRUNCATE).reshape(len(values), -1)
    return out


def _root_rotation(G: np.ndarray, fr: _Frames, fixes: Fixes):
    """Step 6's root: smoothed forward (fx, fz) per frame and the half-angle quaternion
    (qw, qy) of qbetween(forward, +z). Frame 0 is the identity in compat mode (quirk 2)."""
    r_hip, l_hip, r_sdr, l_sdr = FACE_JOINTS
    first, second = (r_hip, l_hip) if fixes.hip_order else (l_hip, r_hip)  # quirk 1
    across = (G[:, first] - G[:, second]) + (G[:, r_sdr] - G[:, l_sdr])
    forward = _smooth(np.stack(_facing(across, fr, "facing")), fr)
    n = np.sqrt(forward[0] * forward[0] + forward[1] * forward[1])
    fr.require_positive(n, lambda i: "smoothed facing direction is zero")
    fx, fz = forward[0] / n, forward[1] / n
    if not fixes.frame0_root:
        fx[fr.starts], fz[fr.starts] = 0.0, 1.0
    qw, qy = 1.0 + fz, -fx
    qn = np.sqrt(qw * qw + qy * qy)
    flat = qn == 0  # facing exactly -z: the reference divides 0 by 0; take 180 deg about +y
    qn[flat], qw[flat], qy[flat] = 1.0, 0.0, 1.0
    return fx, fz, qw / qn, qy / qn


def _rot6d_columns(w, x, y, z):
    """First two columns (M00, M10, M20, M01, M11, M21) of the matrix of unit quaternions."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy + wz), 2.0 * (xz - wy),
            2.0 * (xy - wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz + wx))


def _ik_rot6d(G: np.ndarray, fx: np.ndarray, fz: np.ndarray, fr: _Frames, out: np.ndarray) -> None:
    """Steps 6-7 into ``out`` (21, 6, n): q_j = qbetween(raw axis, bone), local = R^-1 q_j with
    R the parent's q (the root rotation for first links, quirk 3), 6D columns (quirk 4)."""
    bones = G[:, 1:] - G[:, _BONE_PARENT]
    bones /= _norm(bones)
    ax, ay, az = _AXIS
    ux, uy, uz = bones
    w = 1.0 + (ax * ux + ay * uy + az * uz)
    q = np.stack([w, ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux])
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    opposite = n == 0  # bone exactly against its raw axis: the reference divides 0 by 0 (NaN)
    if opposite.any():
        joint = np.nonzero(opposite)[0]
        q[:, opposite], n[opposite] = _HALF_TURN[:, joint], 1.0
    q /= n
    pw, px, py, pz = q[:, _BONE_PARENT[_OTHER_LINKS - 1] - 1]
    cw, cx, cy, cz = q[:, _OTHER_LINKS - 1]
    local = (pw * cw + px * cx + py * cy + pz * cz, pw * cx - px * cw - py * cz + pz * cy,
             pw * cy + px * cz - py * cw - pz * cx, pw * cz - px * cy + py * cx - pz * cw)
    for k, col in enumerate(_rot6d_columns(*local)):
        out[_OTHER_LINKS - 1, k] = col
    # First links: R^-1 q_j with R a yaw, i.e. the x/z rows of q_j's columns turned back by R.
    g = _rot6d_columns(*q[:, _FIRST_LINKS - 1])
    for kx, ky, kz in ((0, 1, 2), (3, 4, 5)):
        out[_FIRST_LINKS - 1, kx] = fz * g[kx] + fx * g[kz]
        out[_FIRST_LINKS - 1, ky] = g[ky]
        out[_FIRST_LINKS - 1, kz] = fz * g[kz] - fx * g[kx]


_CHUNK_FRAMES = 1024  # clips are processed in groups of about this many frames (cache-sized)


def _extract(clips: list, fixes: Fixes, want_intermediates: bool, single: bool):
    arrays = [_checked(c, i, single) for i, c in enumerate(clips)]
    features, extras, group, size = [], [], [], 0
    for k, a in enumerate(arrays):
        group.append(a)
        size += len(a)
        if size >= _CHUNK_FRAMES or k == len(arrays) - 1:
            first = k + 1 - len(group)
            f, e = _extract_group(group, fixes, want_intermediates, single, first)
            features += f
            extras += e
            group, size = [], 0
    return features, extras


def _extract_group(arrays: list, fixes: Fixes, want_intermediates: bool, single: bool, first: int):
    """All steps for clips concatenated along frames (``first``: the index of the first clip)."""
    fr = _Frames([a.shape[0] for a in arrays], single, first)
    P = np.empty((3, JOINTS, fr.total))  # component, joint, frame
    for a, s in zip(arrays, fr.starts):
        P[:, :, s:s + len(a)] = a.transpose(2, 1, 0)
    R = _retarget(P, fr)
    G = _floor_origin_face_z(R, fr)
    fx, fz, qw, qy = _root_rotation(G, fr, fixes)

    n = fr.total - 1  # one row per consecutive pair; a clip's rows start at its first frame
    F = np.empty((FEATURE_DIM, n))
    # Step 9: dq = r[t+1] r[t]^-1 = (w, 0, y, 0); feature arcsin(y) (quirk 5 unless fixed).
    dw = qw[1:] * qw[:-1] + qy[1:] * qy[:-1]
    dy = qy[1:] * qw[:-1] - qw[1:] * qy[:-1]
    if fixes.arcsin_sign:
        dy = np.where(dw < 0.0, -dy, dy)
    np.arcsin(np.clip(dy, -1.0, 1.0), out=F[0])
    d = G[:, :, 1:] - G[:, :, :-1]  # (3, 22, n) displacements t -> t+1
    # Step 8: root velocity in the facing frame of t + 1.
    F[1] = fz[1:] * d[0, 0] - fx[1:] * d[2, 0]
    F[2] = fx[1:] * d[0, 0] + fz[1:] * d[2, 0]
    F[3] = G[1, 0, :-1]
    # Step 10: RIC, root-XZ-relative, in the facing frame of t.
    x, z = G[0] - G[0, 0], G[2] - G[2, 0]
    ric = np.stack([fz * x - fx * z, G[1], fx * x + fz * z])  # (3, 22, N)
    ric_block = F[4:67].reshape(JOINTS - 1, 3, n)
    for c in range(3):
        ric_block[:, c] = ric[c, 1:, :-1]
    _ik_rot6d(G[:, :, :-1], fx[:-1], fz[:-1], fr, F[67:193].reshape(JOINTS - 1, 6, n))
    # Step 11: local velocities in the facing frame of t.
    vel_block = F[193:259].reshape(JOINTS, 3, n)
    vel_block[:, 0] = fz[:-1] * d[0] - fx[:-1] * d[2]
    vel_block[:, 1] = d[1]
    vel_block[:, 2] = fx[:-1] * d[0] + fz[:-1] * d[2]
    # Step 5: contacts (velocity only, quirk 9).
    dc = d[:, _CONTACT_JOINTS]
    F[259:263] = (dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2]) < FEET_THRESHOLD

    out = np.ascontiguousarray(F.T, dtype=np.float32)
    spans = [(int(s), int(s + t)) for s, t in zip(fr.starts, fr.lengths)]
    features = [out[s:e - 1] for s, e in spans]  # rows across a clip boundary are left out
    if not want_intermediates:
        return features, []
    extras = []
    for s, e in spans:
        zeros = np.zeros(e - s)
        extras.append({
            "retargeted": R[:, :, s:e].transpose(2, 1, 0).copy(),
            "global_positions": G[:, :, s:e].transpose(2, 1, 0).copy(),
            "ric_positions": ric[:, :, s:e].transpose(2, 1, 0).copy(),
            "l_velocity": F[1:3, s:e - 1].T.copy(),
            "root_rotation": np.stack([qw[s:e], zeros, qy[s:e], zeros], axis=-1),
        })
    return features, extras
