"""AMASS motion files (``.npz``): SMPL+H G ``*_poses.npz`` and SMPL-X G ``*_stageii.npz``.

Layouts (shared/docs/sources.md §4.2; the SMPL-X order checked against smplx 0.1.28's
``SMPLX.forward``, which concatenates root, body, jaw, left eye, right eye, left hand, right hand):

* SMPL+H G: ``poses`` (T, 156) axis-angle = root 3, 21 body joints 63, left hand 45, right hand 45
  (the SMPL-H joint order, 52 x 3); ``trans`` (T, 3) metres; ``betas`` (B,) (16 in the release);
  ``dmpls`` (T, 8) optional; ``gender`` a 0-d string, unicode or bytes (the two official samples
  differ); ``mocap_framerate`` a 0-d float64, sometimes float32-rounded (120.00004577636719).
  The official samples also carry ``marker_data`` (T, M, 3) with NaN for lost markers and
  ``marker_labels`` (M,) bytes.
* SMPL-X G [S]: ``mocap_frame_rate``; ``poses`` (T, 165) = root 3, body 63, jaw 3, left eye 3,
  right eye 3, left hand 45, right hand 45 (the SMPL-X joint order, 55 x 3); the split copies
  ``root_orient``, ``pose_body``, ``pose_jaw``, ``pose_eye`` (6), ``pose_hand`` (90); and
  ``surface_model_type``. Either frame-rate spelling is accepted in either layout.
* Subject ``shape.npz`` files hold ``betas``/``gender`` and no motion: :class:`NoMotionData`.

Files are opened with ``allow_pickle=False`` and only the keys above are read (a stage-ii file's
other keys, pickled or not, are listed in ``source_meta["other_keys"]`` and left alone). The
world is z up (frame ``z_up``). Without a body model, joints come from forward kinematics on the
default rest skeleton with the root joint at ``trans``; the real model puts it at
``trans + J0(betas)``, a per-subject constant the default skeleton cannot know.

API: :func:`read_amass_npz` (one file -> ``ClipRecord``), :func:`peek_amass` (layout and gender
without the motion, to pick a body model), :func:`split_poses`, :func:`normalise_fps`.
"""

from __future__ import annotations

import os
import struct
import tokenize
import zipfile
from typing import Any

import numpy as np

from stages.readers.paths import file_sha256
from schemas.clip import ClipRecord
from stages.geometry.kinematics import forward_kinematics
from stages.geometry.rotations import axis_angle_to_matrix
from schemas.skeletons import get_skeleton
from stages.readers.errors import ReaderError

SOURCE = "amass"
FRAME = "z_up"
LAYOUTS = ("smplh", "smplx")
POSE_WIDTH = {"smplh": 156, "smplx": 165}
SKELETON = {"smplh": "smplh52", "smplx": "smplx55"}
# Column slices of ``poses`` per layout (sources.md §4.2, §6.2-6.3).
POSE_SLICES: dict[str, dict[str, slice]] = {
    "smplh": {"root": slice(0, 3), "body": slice(3, 66), "left_hand": slice(66, 111),
              "right_hand": slice(111, 156)},
    "smplx": {"root": slice(0, 3), "body": slice(3, 66), "jaw": slice(66, 69), "left_eye": slice(69, 72),
              "right_eye": slice(72, 75), "left_hand": slice(75, 120), "right_hand": slice(120, 165)},
}
# SMPL-X G split keys and the ``poses`` columns each one copies.
SPLIT_KEYS = {"root_orient": slice(0, 3), "pose_body": slice(3, 66), "pose_jaw": slice(66, 69),
              "pose_eye": slice(69, 75), "pose_hand": slice(75, 165)}
FRAMERATE_KEYS = ("mocap_framerate", "mocap_frame_rate")
GENDERS = ("male", "female", "neutral")
DMPL_COMPONENTS = 8
FPS_ROUNDING_TOLERANCE = 1e-3  # featp_2_fps.json has 120.00004577636719 and 59.9999885559082 (§4.1)
SPLIT_TOLERANCE = 1e-6  # [I] split keys should be exact copies of the poses columns
# What numpy's npz/npy parsing and zipfile raise on a damaged archive (found by fuzzing: a flipped
# header byte gives tokenize.TokenError or SyntaxError, a flipped zip version NotImplementedError).
_DAMAGE = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, RuntimeError, SyntaxError,
           tokenize.TokenError, struct.error, OverflowError, MemoryError)
_READ_KEYS = {"poses", "trans", "betas", "gender", "dmpls", "marker_data", "marker_labels",
              "surface_model_type", *FRAMERATE_KEYS, *SPLIT_KEYS}


class AmassFormatError(ReaderError):
    """An AMASS ``.npz`` is unreadable or malformed; the message names the file, the key and why."""


class NoMotionData(ReaderError):
    """The file is a subject ``shape.npz`` (betas and gender, no poses): skip it, it is no clip."""


def normalise_fps(raw: float) -> float:
    """The nearest integer when ``raw`` is within 1e-3 of it (float32-rounded rates), else ``raw``."""
    nearest = round(float(raw))
    return float(nearest) if abs(float(raw) - nearest) <= FPS_ROUNDING_TOLERANCE else float(raw)


def split_poses(poses: np.ndarray, layout: str) -> dict[str, np.ndarray]:
    """``poses`` (T, 156) or (T, 165) cut into root, body, left_hand, right_hand (and jaw,
    left_eye, right_eye for SMPL-X) axis-angle blocks (T, 3k); views, not copies."""
    if layout not in POSE_SLICES:
        raise ValueError(f"unknown AMASS layout {layout!r} (known: {', '.join(LAYOUTS)})")
    poses = np.asarray(poses)
    if poses.ndim != 2 or poses.shape[1] != POSE_WIDTH[layout]:
        raise ValueError(f"{layout} poses must be (T, {POSE_WIDTH[layout]}), got {poses.shape}")
    return {name: poses[:, cols] for name, cols in POSE_SLICES[layout].items()}


# -- loading --------------------------------------------------------------------------------------
class _Npz:
    """The opened archive: key access that turns every failure into an AmassFormatError."""

    def __init__(self, path: str):
        self.path = path
        try:
            self._npz = np.load(path, allow_pickle=False)
        except _DAMAGE as exc:
            raise AmassFormatError(f"{path}: not a readable .npz archive (truncated or corrupt?): "
                                   f"{type(exc).__name__}: {exc}") from exc
        if not isinstance(self._npz, np.lib.npyio.NpzFile):
            raise AmassFormatError(f"{path}: expected an .npz archive of named arrays, got a single .npy array")
        self.keys = frozenset(self._npz.files)

    def close(self) -> None:
        self._npz.close()

    def fail(self, key: str, why: str) -> AmassFormatError:
        return AmassFormatError(f"{self.path}: key {key!r}: {why}")

    def get(self, key: str) -> np.ndarray:
        try:
            return self._npz[key]
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise self.fail(key, "is a pickled object array; AMASS motion keys are plain arrays and "
                                     "pickles are not loaded") from exc
            raise self.fail(key, f"cannot be read: {exc}") from exc
        except _DAMAGE as exc:
            raise self.fail(key, f"cannot be read (truncated or corrupt member?): {type(exc).__name__}: {exc}") \
                from exc

    def float_array(self, key: str, shape: tuple[int | None, ...], allow_nan: bool = False,
                    arr: np.ndarray | None = None) -> np.ndarray:
        """``key`` (or its already read ``arr``) as a float64 array of ``shape`` (None = any size
        >= 1), finite unless ``allow_nan`` (then NaN is kept but infinity still refused)."""
        arr = self.get(key) if arr is None else arr
        if not np.issubdtype(arr.dtype, np.floating):
            raise self.fail(key, f"expected a float array, got dtype {arr.dtype}")
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
            raise self.fail(key, f"expected shape {want}, got {arr.shape}")
        if any(a == 0 for a in arr.shape):
            raise self.fail(key, f"is empty (shape {arr.shape})")
        arr = arr.astype(np.float64)
        bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
        if bad.any():
            where = np.argwhere(bad)[0]
            what = "infinite values" if allow_nan else "NaN or infinite values"
            raise self.fail(key, f"contains {what} (first at index {tuple(int(i) for i in where)})")
        return arr

    def text(self, key: str) -> tuple[str, str]:
        """A 0-d string (unicode or bytes) -> (stripped text, "str" | "bytes")."""
        arr = self.get(key)
        if arr.ndim != 0 or arr.dtype.kind not in "US":
            raise self.fail(key, f"expected a 0-d string, got dtype {arr.dtype} shape {arr.shape}")
        value = arr.item()
        if isinstance(value, bytes):
            try:
                return value.decode("utf-8").strip(), "bytes"
            except UnicodeDecodeError as exc:
                raise self.fail(key, f"bytes are not UTF-8 text: {value!r}") from exc
        return str(value).strip(), "str"


def _read_framerate(npz: _Npz) -> tuple[float, str]:
    present = [k for k in FRAMERATE_KEYS if k in npz.keys]
    if not present:
        raise AmassFormatError(f"{npz.path}: no frame rate: neither {FRAMERATE_KEYS[0]!r} nor "
                               f"{FRAMERATE_KEYS[1]!r} is present")
    values = {}
    for key in present:
        arr = npz.get(key)
        if arr.size != 1 or arr.ndim > 1 or not (np.issubdtype(arr.dtype, np.floating)
                                                 or np.issubdtype(arr.dtype, np.integer)):
            raise npz.fail(key, f"expected a 0-d number, got dtype {arr.dtype} shape {arr.shape}")
        value = float(arr.reshape(()))
        if not np.isfinite(value) or value <= 0:
            raise npz.fail(key, f"frame rate must be a positive finite number, got {value!r}")
        values[key] = value
    if len(values) == 2 and abs(values[FRAMERATE_KEYS[0]] - values[FRAMERATE_KEYS[1]]) > 1e-9:
        raise npz.fail(FRAMERATE_KEYS[1], f"is {values[FRAMERATE_KEYS[1]]!r} but {FRAMERATE_KEYS[0]!r} is "
                                          f"{values[FRAMERATE_KEYS[0]]!r}")
    return values[present[0]], present[0]


def _read_poses(npz: _Npz) -> tuple[np.ndarray, str]:
    """(poses (T, W) float64, layout); ``poses`` rebuilt from the split keys when only they exist."""
    if "poses" in npz.keys:
        arr = npz.get("poses")
        if arr.ndim != 2 or arr.shape[1] not in POSE_WIDTH.values():
            raise npz.fail("poses", f"expected (T, 156) SMPL+H or (T, 165) SMPL-X axis-angle, got {arr.shape}")
        layout = "smplh" if arr.shape[1] == POSE_WIDTH["smplh"] else "smplx"
        return npz.float_array("poses", (None, POSE_WIDTH[layout]), arr=arr), layout
    missing = [k for k in SPLIT_KEYS if k not in npz.keys]
    if missing:
        raise npz.fail("poses", f"missing (and no complete set of split keys: {', '.join(missing)} absent)")
    blocks = [npz.float_array(k, (None, cols.stop - cols.start)) for k, cols in SPLIT_KEYS.items()]
    if len({b.shape[0] for b in blocks}) != 1:
        raise npz.fail("pose_body", f"split keys differ in frame count: {[b.shape[0] for b in blocks]}")
    return np.concatenate(blocks, axis=1), "smplx"


def _check_split_keys(npz: _Npz, poses: np.ndarray, layout: str) -> list[str]:
    """Split keys present must copy their ``poses`` columns; returns the keys checked."""
    cols_of = dict(SPLIT_KEYS)
    if layout == "smplh":  # human_body_prior's SMPL+H naming: root, body, both hands (90)
        cols_of = {"root_orient": slice(0, 3), "pose_body": slice(3, 66), "pose_hand": slice(66, 156)}
    checked = []
    for key, cols in cols_of.items():
        if key not in npz.keys:
            continue
        block = npz.float_array(key, (poses.shape[0], cols.stop - cols.start))
        diff = float(np.max(np.abs(block - poses[:, cols])))
        if diff > SPLIT_TOLERANCE:
            raise npz.fail(key, f"disagrees with poses[:, {cols.start}:{cols.stop}] (max difference {diff:.3g})")
        checked.append(key)
    return checked


def _read_markers(npz: _Npz, frames: int) -> tuple[np.ndarray | None, list[str] | None]:
    if "marker_data" not in npz.keys:
        return None, None
    markers = npz.float_array("marker_data", (frames, None, 3), allow_nan=True)
    if "marker_labels" not in npz.keys:
        return markers, None
    arr = npz.get("marker_labels")
    if arr.dtype.kind not in "US" or arr.shape != (markers.shape[1],):
        raise npz.fail("marker_labels", f"expected ({markers.shape[1]},) strings, got dtype {arr.dtype} "
                                        f"shape {arr.shape}")
    try:
        labels = [v.decode("utf-8").strip() if isinstance(v, bytes) else str(v).strip() for v in arr.tolist()]
    except UnicodeDecodeError as exc:
        raise npz.fail("marker_labels", "bytes are not UTF-8 text") from exc
    return markers, labels


def _path_parts(rel: str) -> tuple[str | None, str | None]:
    """(dataset, subject) from ``<Dataset>/<subject>/<file>``; None where the path is shorter."""
    parts = rel.split("/")
    return (parts[0] if len(parts) >= 2 else None), (parts[1] if len(parts) >= 3 else None)


def _is_shape_file(npz: _Npz) -> bool:
    return "betas" in npz.keys and not npz.keys & {"poses", "trans", *SPLIT_KEYS}


def _shape_file_error(npz: _Npz) -> NoMotionData:
    return NoMotionData(f"{npz.path}: subject shape file, no poses (keys: {', '.join(sorted(npz.keys))}); "
                        f"not a motion clip")


def _read_gender(npz: _Npz) -> tuple[str, str]:
    if "gender" not in npz.keys:
        raise npz.fail("gender", "missing")
    gender, encoding = npz.text("gender")
    if gender.lower() not in GENDERS:
        raise npz.fail("gender", f"expected one of {', '.join(GENDERS)}, got {gender!r}")
    return gender.lower(), encoding


def _poses_width(npz: _Npz) -> int | None:
    """The column count in the ``poses`` member's .npy header, without reading its data (None
    when the header does not give a 2-d shape)."""
    try:
        with zipfile.ZipFile(npz.path) as zf, zf.open("poses.npy") as fh:
            version = np.lib.format.read_magic(fh)
            header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                      else np.lib.format.read_array_header_2_0)
            shape, _, _ = header(fh)
    except (KeyError, *_DAMAGE) as exc:
        raise npz.fail("poses", f"cannot read its header (truncated or corrupt member?): {exc}") from exc
    return int(shape[1]) if len(shape) == 2 else None


def peek_amass(path: str | os.PathLike) -> tuple[str, str]:
    """(layout "smplh" | "smplx", gender) of an AMASS file without reading its motion (to pick
    the body model before :func:`read_amass_npz`). :class:`NoMotionData` for shape files,
    :class:`AmassFormatError` when the layout or gender cannot be told."""
    npz = _Npz(os.fspath(path))
    try:
        if _is_shape_file(npz):
            raise _shape_file_error(npz)
        if "poses" in npz.keys:
            width = _poses_width(npz)
            if width not in POSE_WIDTH.values():
                raise npz.fail("poses", f"expected (T, 156) SMPL+H or (T, 165) SMPL-X axis-angle, got "
                                        f"{width} columns")
            layout = "smplh" if width == POSE_WIDTH["smplh"] else "smplx"
        elif set(SPLIT_KEYS) <= npz.keys:
            layout = "smplx"
        else:
            raise npz.fail("poses", "missing")
        return layout, _read_gender(npz)[0]
    finally:
        npz.close()


# -- joints ---------------------------------------------------------------------------------------
def _joints_from_model(path: str, model: Any, layout: str, poses: np.ndarray, trans: np.ndarray,
                       betas: np.ndarray) -> tuple[np.ndarray, list[str]]:
    from stages.body.models import BodyModelError, joints_from_pose

    if model.model_type != layout:
        raise ReaderError(f"{path}: a {layout} file needs a {layout} body model, got a {model.model_type} "
                          f"model ({model.path})")
    if model.config.use_pca:
        raise ReaderError(f"{path}: AMASS hand poses are full axis-angle; load the {layout} model with "
                          f"use_pca=False")
    blocks = split_poses(poses, layout)
    extra = {}
    if layout == "smplx":
        extra = {"jaw_pose": blocks["jaw"], "leye_pose": blocks["left_eye"], "reye_pose": blocks["right_eye"]}
    used = betas[:model.num_betas]
    try:
        joints = joints_from_pose(model, blocks["root"], blocks["body"], used, trans,
                                  left_hand_pose=blocks["left_hand"], right_hand_pose=blocks["right_hand"],
                                  **extra)
    except BodyModelError as exc:
        raise ReaderError(f"{path}: body model {model.path} refused the poses: {exc}") from exc
    notes = [f"joints from the {model.provenance}, with trans"]
    if betas.shape[0] > model.num_betas:
        notes.append(f"betas truncated from {betas.shape[0]} to the model's {model.num_betas}")
    elif betas.shape[0] < model.num_betas:
        notes.append(f"betas zero-padded from {betas.shape[0]} to the model's {model.num_betas}")
    return joints.astype(np.float32), notes


def _joints_from_default(skeleton: str, rotations: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, list[str]]:
    from stages.body.models import DEFAULT_REST_PROVENANCE, default_rest_offsets

    offsets = default_rest_offsets(skeleton)
    offsets[0] = 0.0  # root joint at trans (the template pelvis J0 is unknown without the model)
    joints = forward_kinematics(rotations, offsets, get_skeleton(skeleton).parents, trans)
    notes = [f"joints: forward kinematics on the {DEFAULT_REST_PROVENANCE} ({skeleton}; finger, jaw and eye "
             f"joints placed by our choice), root joint at trans; the body model would put it at "
             f"trans + J0(betas), so positions are off by a per-subject constant"]
    return joints.astype(np.float32), notes


# -- the reader -----------------------------------------------------------------------------------
def read_amass_npz(path: str | os.PathLike, rel: str | None = None, digest: str | None = None,
                   body_model: Any = None) -> ClipRecord:
    """Read one AMASS motion ``.npz`` (SMPL+H G or SMPL-X G) into a validated ``ClipRecord``.

    ``rel`` is the path relative to the AMASS root (``<Dataset>/<subject>/<name>.npz``; default:
    the file name) and gives the clip id (``rel`` without ``.npz``), ``dataset`` and ``subject``;
    ``digest`` its sha256 when the caller has it. ``body_model`` (a loaded
    ``stages.body.models.BodyModel`` of the file's type) gives the joints; without it they come
    from the default rest skeleton. Raises :class:`NoMotionData` for subject shape files and
    :class:`AmassFormatError` naming the key for every malformed one.
    """
    path = os.fspath(path)
    rel = (rel if rel is not None else os.path.basename(path)).replace(os.sep, "/")
    npz = _Npz(path)
    try:
        if _is_shape_file(npz):
            raise _shape_file_error(npz)
        poses, layout = _read_poses(npz)
        frames = poses.shape[0]
        split_checked = _check_split_keys(npz, poses, layout) if "poses" in npz.keys else list(SPLIT_KEYS)
        if "trans" not in npz.keys:
            raise npz.fail("trans", "missing (every AMASS motion file has a (T, 3) root translation)")
        trans = npz.float_array("trans", (frames, 3))
        if "betas" not in npz.keys:
            raise npz.fail("betas", "missing")
        betas = npz.float_array("betas", (None,))
        gender, gender_encoding = _read_gender(npz)
        fps_raw, framerate_key = _read_framerate(npz)
        surface = None
        if "surface_model_type" in npz.keys:
            surface, _ = npz.text("surface_model_type")
            if surface.lower() != layout:
                raise npz.fail("surface_model_type", f"says {surface!r} but poses has {poses.shape[1]} columns "
                                                     f"({layout})")
        dmpls = (npz.float_array("dmpls", (frames, DMPL_COMPONENTS)) if "dmpls" in npz.keys else None)
        markers, marker_labels = _read_markers(npz, frames)
        other_keys = sorted(npz.keys - (_READ_KEYS - set(SPLIT_KEYS)) - set(split_checked))
    finally:
        npz.close()

    skeleton = SKELETON[layout]
    n_joints = POSE_WIDTH[layout] // 3
    axis_angle = poses.reshape(frames, n_joints, 3)
    rot64 = axis_angle_to_matrix(axis_angle)
    if body_model is not None:
        joints, notes = _joints_from_model(path, body_model, layout, poses, trans, betas)
    else:
        joints, notes = _joints_from_default(skeleton, rot64, trans)
    fps = normalise_fps(fps_raw)
    if fps != fps_raw:
        notes.append(f"{framerate_key} {fps_raw!r} rounded to {fps:g} (kept in source_meta.mocap_framerate_raw)")
    dataset, subject = _path_parts(rel)
    source_meta: dict[str, Any] = {
        "dataset": dataset, "subject": subject, "gender": gender, "gender_encoding": gender_encoding,
        "betas": [float(b) for b in betas], "num_betas": int(betas.shape[0]), "model_type": layout,
        "surface_model_type": surface, "mocap_framerate_raw": fps_raw, "framerate_key": framerate_key,
        "split_keys": split_checked, "other_keys": other_keys, "has_dmpls": dmpls is not None,
    }
    channels = {"axis_angle": axis_angle[None].copy()}
    if dmpls is not None:
        channels["dmpls"] = dmpls[None]
    if markers is not None:
        missing = int(np.isnan(markers).any(axis=-1).sum())
        channels["markers"] = markers.reshape(frames, -1)[None]
        source_meta.update(marker_labels=marker_labels, num_markers=int(markers.shape[1]),
                           markers_missing=missing)
        if missing:
            notes.append(f"markers: {missing} (frame, marker) entries are NaN (lost markers), kept as NaN")
    joints = joints[None]
    record = ClipRecord(
        clip_id=rel[:-len(".npz")] if rel.endswith(".npz") else rel, source=SOURCE, fps=fps, skeleton=skeleton,
        joints=joints, valid=np.isfinite(joints).all(axis=(-2, -1)), frame=FRAME, source_meta=source_meta,
        provenance={"path": rel, "digest": digest or file_sha256(path), "frame_range": [0, frames],
                    "notes": notes},
        rotations=rot64.astype(np.float32)[None], root=trans.astype(np.float32)[None], channels=channels)
    return record.validate()
