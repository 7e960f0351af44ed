"""Human3.6M motion-prediction exp-map text files (``S*/<action>_<n>.txt``; sources.md §5.1).

Each file is comma-separated text, one frame per line at 50 Hz, 99 values per line:

* columns 0-2: root translation *increment* (mm) of this frame, in the previous root frame;
* columns 3-5: root rotation *increment* (exp map);
* columns 3j+3 .. 3j+5: exp map (axis x angle, radians) of joint j = 0..31 (joint 0 = root).

This module provides

* :func:`parse_expmap_text` - strict parser, ``H36MFormatError`` naming file, line and reason;
* :func:`revert_root` - accumulation of the root increments, numerically as the Martinez et al.
  (2017) reference ``revert_coordinate_space`` does (R_t = exp(w_t) R_{t-1},
  T_t = T_{t-1} + R_{t-1}^T d_t, R_{-1} = I, T_{-1} = 0);
* :func:`martinez_fkl` - the reference ``fkl``, quirks included (angles added to the bone offsets
  as millimetres, translation channels never read, final (x, z, y) column swap), batched;
* :func:`correct_fk` - textbook FK: root at the accumulated translation, constant bone lengths;
* :func:`read_h36m_expmap` - a :class:`schemas.clip.ClipRecord`;
* :func:`subject_split` - the LTD-style subject protocol (train S1,S6,S7,S8,S9; val S11; test S5).

Everything here is written from the descriptions in ``shared/docs/sources.md`` §5.1/§6.5 and
``shared/oracle/h36m/README.md``; the numbers (parents, offsets, rotation index order) are facts
from una-dinosauria/human-motion-prediction ``src/forward_kinematics.py`` as transcribed there.

Coordinate frame. The data's internal axes are y up (the rest skeleton's head is at +y), the toes
point to +z and the body's left is at +x (LeftUpLeg offset +132.9 mm): a right-handed y-up frame
like SMPL's, so the reader tags it ``"canonical"`` (not ``"z_up"``: the z-up look of the reference
output comes from its final column swap, which is a reflection). The world is the first frame's
root frame (R0 = identity), which is not level: in S1 walking_1 the floor is tilted about 22
degrees (oracle README, quirk 3). ``provenance.notes`` says so.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence

import numpy as np

from schemas.clip import ClipRecord
from stages.geometry.kinematics import forward_kinematics
from stages.geometry.rotations import axis_angle_to_matrix
from schemas.skeletons import H36M_32
from stages.readers.errors import ReaderError

__all__ = [
    "H36MFormatError", "NUM_COLUMNS", "NUM_JOINTS", "FPS", "SKELETON", "SOURCE", "ACTIONS",
    "SPLITS", "parse_expmap_text", "revert_root", "accumulate_root", "martinez_fkl", "correct_fk",
    "local_pose", "parse_clip_name", "subject_split", "split_files", "read_h36m_expmap",
]

NUM_COLUMNS = 99
NUM_JOINTS = 32
FPS = 50.0
SKELETON = "h36m32"
SOURCE = "h36m_expmap"
LABEL_SPACE = "h36m_action"
# sources.md §5.1, in that order; the label id is the index.
ACTIONS = ("directions", "discussion", "eating", "greeting", "phoning", "posing", "purchases",
           "sitting", "sittingdown", "smoking", "takingphoto", "waiting", "walking", "walkingdog",
           "walkingtogether")
# sources.md §5.1, LTD-style protocol.
SPLITS = {"train": ("S1", "S6", "S7", "S8", "S9"), "val": ("S11",), "test": ("S5",)}

PARENTS = H36M_32.parents
OFFSETS_MM = H36M_32.offsets_array()  # (32, 3), mm, sources.md §6.5
# The reference's per-joint ``rotInd`` triples, 1-based into the 99 columns (sources.md §6.5,
# transcribed from una-dinosauria/human-motion-prediction src/forward_kinematics.py). Only the
# angle (position) term of ``martinez_fkl`` uses them. They number the joints that have an entry
# consecutively, so from joint 6 on a joint's triple is NOT its own exp map (columns 3j+3..3j+5)
# but that of an earlier joint: e.g. joint 6 gets columns 18-20 (joint 5's exp map).
_ROT_IND_1BASED: tuple[tuple[int, ...], ...] = (
    (5, 6, 4), (8, 9, 7), (11, 12, 10), (14, 15, 13), (17, 18, 16), (),
    (20, 21, 19), (23, 24, 22), (26, 27, 25), (29, 30, 28), (),
    (32, 33, 31), (35, 36, 34), (38, 39, 37), (41, 42, 40), (),
    (44, 45, 43), (47, 48, 46), (50, 51, 49), (53, 54, 52), (56, 57, 55), (),
    (59, 60, 58), (),
    (62, 63, 61), (65, 66, 64), (68, 69, 67), (71, 72, 70), (74, 75, 73), (),
    (77, 78, 76), ())
_TERM_JOINTS = np.array([j for j, t in enumerate(_ROT_IND_1BASED) if t])
_TERM_COLUMNS = np.array([[c - 1 for c in t] for t in _ROT_IND_1BASED if t])  # 0-based
_EPS32 = float(np.finfo(np.float32).eps)  # the reference's guard in its divisions


class H36MFormatError(ReaderError):
    """A Human3.6M exp-map text file is malformed (message: file, line, reason)."""


# --------------------------------------------------------------------------------------------------
# parsing
# --------------------------------------------------------------------------------------------------

def parse_expmap_text(data: bytes, name: str | os.PathLike = "<bytes>") -> np.ndarray:
    """Rows of an exp-map text file as a (T, 99) float64 array.

    Lines are comma-separated decimal numbers; ``\\r\\n`` endings and trailing blank lines are
    accepted. Raises :class:`H36MFormatError` naming ``name``, the 1-based line and the reason for
    an empty file, a non-ASCII byte, a blank line inside the data, a wrong column count or a
    non-numeric or non-finite value.
    """
    name = os.fspath(name)
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogateescape")
    try:
        text = bytes(data).decode("ascii")
    except UnicodeDecodeError as exc:
        line = bytes(data)[:exc.start].count(b"\n") + 1
        raise H36MFormatError(f"{name}: line {line}: non-ASCII byte at offset {exc.start}") from None
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise H36MFormatError(f"{name}: line 1: empty file (no frames)")
    out = np.empty((len(lines), NUM_COLUMNS), dtype=np.float64)
    for i, line in enumerate(lines):
        fields = line.rstrip("\r").split(",")
        if len(fields) != NUM_COLUMNS:
            what = "blank line" if not line.strip() else f"{len(fields)} columns"
            raise H36MFormatError(f"{name}: line {i + 1}: expected {NUM_COLUMNS} comma-separated "
                                  f"values, got {what}")
        try:
            if "_" in line:  # float() accepts digit groups ("1_0" -> 10.0); the format has none
                raise ValueError
            out[i] = [float(f) for f in fields]
        except ValueError:
            bad = next(k for k, f in enumerate(fields) if not _is_float(f))
            raise H36MFormatError(f"{name}: line {i + 1}: column {bad}: not a number: "
                                  f"{fields[bad][:40]!r}") from None
        if not np.isfinite(out[i]).all():
            bad = int(np.flatnonzero(~np.isfinite(out[i]))[0])
            raise H36MFormatError(f"{name}: line {i + 1}: column {bad}: non-finite value "
                                  f"{fields[bad].strip()[:40]!r}")
    return out


def _is_float(s: str) -> bool:
    if "_" in s:
        return False
    try:
        float(s)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------------------------
# reference-style rotations (row-vector convention, the reference's epsilon guards)
# --------------------------------------------------------------------------------------------------

def _skew(k: np.ndarray) -> np.ndarray:
    z = np.zeros_like(k[..., 0])
    return np.stack([np.stack([z, -k[..., 2], k[..., 1]], -1),
                     np.stack([k[..., 2], z, -k[..., 0]], -1),
                     np.stack([-k[..., 1], k[..., 0], z], -1)], -2)


def _ref_expmap_to_matrix(r: np.ndarray, reference_precision: bool = True) -> np.ndarray:
    """Rodrigues' formula with the axis taken as r / (|r| + eps32), as the reference does.

    With ``reference_precision`` the angle, axis, sine and cosine are float32 (the reference
    receives float32 rows and, under NumPy 2, keeps those steps in float32); the skew matrix and
    the sum are float64. Measured on S1 walking_1 this reproduces the reverted oracle to float32
    representability; computing the cosine in float64 instead shifts the reverted translation by
    2.3e-3 mm. Without it everything is float64.
    """
    r = np.asarray(r)
    if reference_precision:
        r = r.astype(np.float32)
        theta = np.linalg.norm(r, axis=-1)
        k = (r / (theta + np.float32(_EPS32))[..., None]).astype(np.float64)
        s = np.sin(theta).astype(np.float64)
        c = (np.float32(1.0) - np.cos(theta)).astype(np.float64)
    else:
        r = r.astype(np.float64)
        theta = np.linalg.norm(r, axis=-1)
        k = r / (theta + _EPS32)[..., None]
        s, c = np.sin(theta), 1.0 - np.cos(theta)
    K = _skew(k)
    return np.eye(3) + s[..., None, None] * K + c[..., None, None] * (K @ K)


def _ref_matrix_to_expmap(R: np.ndarray) -> np.ndarray:
    """Matrix -> exp map through a quaternion, with the reference's epsilon guards (angle <= pi)."""
    R = np.asarray(R, dtype=np.float64)
    r = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    rn = np.linalg.norm(r, axis=-1)
    axis = r / (rn + _EPS32)[..., None]
    theta = np.arctan2(rn / 2.0, (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0)
    qw = np.cos(theta / 2.0)
    qv = axis * np.sin(theta / 2.0)[..., None]
    qvn = np.linalg.norm(qv, axis=-1)
    axis2 = qv / (qvn + _EPS32)[..., None]
    angle = np.mod(2.0 * np.arctan2(qvn, qw) + 2.0 * np.pi, 2.0 * np.pi)
    flip = angle > np.pi
    angle = np.where(flip, 2.0 * np.pi - angle, angle)
    axis2 = np.where(flip[..., None], -axis2, axis2)
    return axis2 * angle[..., None]


# --------------------------------------------------------------------------------------------------
# root accumulation
# --------------------------------------------------------------------------------------------------

def _check_rows(expmap, what: str = "expmap") -> np.ndarray:
    a = np.asarray(expmap)
    if a.ndim < 1 or a.shape[-1] != NUM_COLUMNS:
        raise ValueError(f"{what}: expected shape (..., {NUM_COLUMNS}), got {a.shape}")
    if not np.issubdtype(a.dtype, np.floating) and not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"{what}: expected a numeric array, got dtype {a.dtype}")
    return a.astype(np.float64)


def accumulate_root(expmap, reference_precision: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Accumulated root rotations (T, 3, 3) (row-vector convention) and translations (T, 3), mm.

    R_t = exp(w_t) R_{t-1}, T_t = T_{t-1} + R_{t-1}^T d_t with R_{-1} = I, T_{-1} = 0, where d_t
    are columns 0-2 and w_t columns 3-5 of row t. The products are float64; the increments'
    matrices follow ``_ref_expmap_to_matrix(reference_precision)``. The recurrence is
    sequential; the per-frame work is a 3x3 product.
    """
    rows = _check_rows(expmap)
    if rows.ndim != 2:
        raise ValueError(f"expmap: expected shape (T, {NUM_COLUMNS}), got {rows.shape}")
    deltas = _ref_expmap_to_matrix(rows[:, 3:6], reference_precision)
    steps = rows[:, 0:3]
    n = rows.shape[0]
    rots = np.empty((n, 3, 3))
    trans = np.empty((n, 3))
    R_prev = np.eye(3)
    T_prev = np.zeros(3)
    for t in range(n):
        T_prev = T_prev + R_prev.T @ steps[t]
        R_prev = deltas[t] @ R_prev
        rots[t] = R_prev
        trans[t] = T_prev
    return rots, trans


def revert_root(expmap, reference_precision: bool = True) -> np.ndarray:
    """(T, 99) rows with the accumulated root: T_t in columns 0-2, log(R_t) in columns 3-5.

    Columns 6-98 are copied. With ``reference_precision`` (default) the input is first rounded to
    float32, as the reference reader does, and the output is float32-representable (the reference
    writes into a copy of its float32 input); the result is float64 either way.
    """
    rows = _check_rows(expmap)
    if reference_precision:
        rows = rows.astype(np.float32).astype(np.float64)
    rots, trans = accumulate_root(rows, reference_precision)
    out = rows.copy()
    out[:, 0:3] = trans
    out[:, 3:6] = _ref_matrix_to_expmap(rots)
    if reference_precision:
        out = out.astype(np.float32).astype(np.float64)
    return out


# --------------------------------------------------------------------------------------------------
# forward kinematics
# --------------------------------------------------------------------------------------------------

def martinez_fkl(expmap) -> np.ndarray:
    """The reference ``fkl`` on rows (..., 99) -> (..., 96), mm, columns swapped to (x, z, y).

    Reproduced as-is (oracle README, "Quirks"): channels 0-2 are never read; each joint with a
    ``rotInd`` entry gets the three columns of that entry, in its order (e2, e3, e1), added to its
    bone offset as millimetres (for the root, columns 4, 5, 3, replacing the translation). The
    entries number the joints that have one consecutively, so from joint 6 on they are another
    joint's exp map, not the joint's own (see ``_ROT_IND_1BASED``). Row vectors,
    p_j = (offset_j + a_j) R_parent + p_parent and R_j = exp(w_j) R_parent. The input is used at
    the precision given (round it to float32 first to match the reference reader); the joint
    rotations use the reference's float32 Rodrigues steps (see ``_ref_expmap_to_matrix``).
    """
    rows = _check_rows(expmap)
    batch = rows.shape[:-1]
    ang = rows[..., 3:].reshape(batch + (NUM_JOINTS, 3))
    local = _ref_expmap_to_matrix(ang)  # (..., 32, 3, 3)
    term = np.zeros(batch + (NUM_JOINTS, 3))
    term[..., _TERM_JOINTS, :] = rows[..., _TERM_COLUMNS]  # (..., 25, 3), rotInd order
    base = OFFSETS_MM + term  # (..., 32, 3)
    pos = np.empty(batch + (NUM_JOINTS, 3))
    glob = np.empty(batch + (NUM_JOINTS, 3, 3))
    for j in range(NUM_JOINTS):  # parents precede children in this tree's numbering
        p = PARENTS[j]
        if p < 0:
            pos[..., j, :] = base[..., j, :]
            glob[..., j, :, :] = local[..., j, :, :]
        else:
            pos[..., j, :] = (base[..., j, None, :] @ glob[..., p, :, :])[..., 0, :] + pos[..., p, :]
            glob[..., j, :, :] = local[..., j, :, :] @ glob[..., p, :, :]
    return pos[..., [0, 2, 1]].reshape(batch + (NUM_JOINTS * 3,))


def _local_rotations(joint_expmap: np.ndarray) -> np.ndarray:
    """Column-convention local rotations (..., 32, 3, 3) for ``stages.geometry.kinematics``.

    The data's exp maps act on row vectors (v -> v exp(w)); as column vectors that is
    exp(w)^T = exp(-w).
    """
    return axis_angle_to_matrix(-np.ascontiguousarray(joint_expmap, dtype=np.float64))


def local_pose(expmap) -> np.ndarray:
    """Root-free pose (..., 32, 3) in metres, internal axes: root at the origin, root rotation
    identity (columns 0-5 ignored), constant bone lengths (the reference offsets)."""
    rows = _check_rows(expmap)
    rot = _local_rotations(rows[..., 3:].reshape(rows.shape[:-1] + (NUM_JOINTS, 3)))
    rot[..., 0, :, :] = np.eye(3)
    return forward_kinematics(rot, OFFSETS_MM, PARENTS) / 1000.0


def correct_fk(expmap) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Textbook FK of a clip (T, 99) of raw (incremental-root) rows.

    Returns ``(joints, local_rotations, root, local)``: joints (T, 32, 3) metres with the root at
    the accumulated translation; column-convention local rotations (T, 32, 3, 3), the root's being
    the accumulated root rotation; root translation (T, 3) metres; the root-free pose (T, 32, 3)
    metres (see :func:`local_pose`). Internal axes (y up), world = first frame's root frame.
    """
    rows = _check_rows(expmap)
    if rows.ndim != 2:
        raise ValueError(f"expmap: expected shape (T, {NUM_COLUMNS}), got {rows.shape}")
    root_rot, root_mm = accumulate_root(rows, reference_precision=False)
    rot = _local_rotations(rows[:, 3:].reshape(-1, NUM_JOINTS, 3))
    local = rot.copy()
    local[:, 0] = np.eye(3)
    local_joints = forward_kinematics(local, OFFSETS_MM, PARENTS) / 1000.0
    rot[:, 0] = np.swapaxes(root_rot, -1, -2)
    joints = forward_kinematics(rot, OFFSETS_MM, PARENTS, root_translation=root_mm) / 1000.0
    return joints, rot, root_mm / 1000.0, local_joints


# --------------------------------------------------------------------------------------------------
# names, splits, reader
# --------------------------------------------------------------------------------------------------

_NAME_RE = re.compile(r"^(S\d+)/([a-z]+)_(\d+)\.txt$")


def parse_clip_name(rel: str) -> dict:
    """``"S1/walking_1.txt"`` (the last two path parts are used) -> subject, action, subaction."""
    parts = str(rel).replace("\\", "/").split("/")
    tail = "/".join(parts[-2:])
    m = _NAME_RE.match(tail)
    if m is None:
        raise H36MFormatError(f"{rel}: line 0: file name is not S<n>/<action>_<n>.txt")
    subject, action, sub = m.group(1), m.group(2), int(m.group(3))
    return {"subject": subject, "action": action, "subaction": sub}


def subject_split(subject: str) -> str:
    """'train' (S1, S6, S7, S8, S9), 'val' (S11) or 'test' (S5); KeyError for other subjects."""
    for split, subjects in SPLITS.items():
        if subject in subjects:
            return split
    raise KeyError(f"subject {subject!r} is in no Human3.6M split "
                   f"({', '.join(f'{k}: {v}' for k, v in SPLITS.items())})")


def _action_label(action: str) -> dict:
    return {"space": LABEL_SPACE, "id": ACTIONS.index(action) if action in ACTIONS else -1,
            "name": action}


def read_h36m_expmap(path: str | os.PathLike, root: str | os.PathLike | None = None,
                     fk: str = "correct") -> ClipRecord:
    """Read ``<root>/S*/<action>_<n>.txt`` into a ClipRecord (one actor, 50 fps, ``h36m32``).

    ``fk="correct"``: joints from :func:`correct_fk` (root at the accumulated translation), with
    ``rotations`` (column-convention local rotations) and ``root``, plus ``channels["local"]`` (the
    root-free pose). ``fk="martinez"``: joints are the reference ``fkl`` of the reverted rows
    (float32 input, quirks kept), with the reference's final column swap undone so that the axes
    are the internal ones (same frame tag), in metres; they contain no root translation, which is
    in ``root``. ``root`` defaults to the directory above the subject directory.
    """
    import hashlib

    if fk not in ("correct", "martinez"):
        raise ValueError(f"fk must be 'correct' or 'martinez', got {fk!r}")
    path = os.fspath(path)
    root = os.path.dirname(os.path.dirname(os.path.abspath(path))) if root is None else os.fspath(root)
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root)).replace(os.sep, "/")
    with open(path, "rb") as fh:
        data = fh.read()
    meta = parse_clip_name(rel)
    rows = parse_expmap_text(data, rel)
    n = rows.shape[0]
    notes = ["columns 0-5 are per-frame root increments; accumulated with R0 = I, T0 = 0, so the "
             "world is the first frame's root frame, which is not level (tilted ~22 deg in "
             "S1 walking_1)",
             "internal axes: y up, toes +z, body's left +x (right-handed); no axis change applied"]
    channels: dict[str, np.ndarray] = {}
    rotations = None
    if fk == "correct":
        joints, rotations, root_m, local = correct_fk(rows)
        channels["local"] = local[None].astype(np.float32)
        rotations = rotations[None].astype(np.float32)
        notes.append("fk=correct: textbook FK, constant bone lengths (reference offsets)")
    else:
        rows32 = rows.astype(np.float32).astype(np.float64)
        reverted = revert_root(rows32)
        joints = martinez_fkl(reverted).reshape(n, NUM_JOINTS, 3)[..., [0, 2, 1]] / 1000.0
        root_m = reverted[:, 0:3] / 1000.0
        notes.append("fk=martinez: reference fkl quirks kept (angles added to offsets as mm, no "
                     "root translation, bone lengths vary ~1 mm); its (x, z, y) swap undone")
    record = ClipRecord(
        clip_id=f"{meta['subject']}_{meta['action']}_{meta['subaction']}", source=SOURCE, fps=FPS,
        skeleton=SKELETON, joints=joints[None].astype(np.float32), valid=np.ones((1, n), dtype=bool),
        frame="canonical", source_meta=dict(meta, split=_split_or_none(meta["subject"])),
        labels=[_action_label(meta["action"])],
        provenance={"path": rel, "digest": hashlib.sha256(data).hexdigest(), "frame_range": [0, n],
                    "notes": notes},
        rotations=rotations, root=root_m[None].astype(np.float32), channels=channels)
    return record.validate()


def _split_or_none(subject: str) -> str | None:
    try:
        return subject_split(subject)
    except KeyError:
        return None


def split_files(paths: Sequence[str | os.PathLike]) -> dict[str, list[str]]:
    """Group file paths (``.../S<n>/<action>_<n>.txt``) by split; unknown subjects are left out."""
    out: dict[str, list[str]] = {k: [] for k in SPLITS}
    for p in paths:
        split = _split_or_none(parse_clip_name(os.fspath(p))["subject"])
        if split is not None:
            out[split].append(os.fspath(p))
    return out
