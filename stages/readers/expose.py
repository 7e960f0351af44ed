"""ExPose outputs as a source: per-detection ``*_params.npz`` folders and DSAG-style h5 chunks.

Two layouts hold the same thing, SMPL-X fits of the people ExPose found in each frame image of an
NTU (or HumanAct12) sample:

* **npz** (what ``vchoutas/expose`` ``demo/demo.py --save-params True`` writes, [S] "vchoutas/expose
  demo.py, save_params branch"): ``expose/<sample>/<stem>_<k:03d>/<stem>_<k:03d>_params.npz`` for
  detection ``k`` (a running index over all detections of the image folder, in image order then
  detector score order) of image ``<stem>.png``, ``stem = <sample>_<frame id:05d>``. Each file holds
  ``fname``, the final-stage tensors (``global_orient`` (1,3,3), ``body_pose`` (21,3,3),
  ``left_hand_pose`` / ``right_hand_pose`` (15,3,3), ``jaw_pose``, ``betas`` (10,), ``expression``,
  ``vertices``, ``joints`` (J,3)) and the camera (``transl`` (3,), ``center`` (2,) box centre in image
  pixels, focal lengths). Poses may also be flattened axis-angle vectors (3 / 63 / 45 values).
* **h5** (the input of skelemoa/dsag ``data_preprosessing_2_persons_init_75.py``,
  models_dsag_umcvae.md §1.1): one row per frame image, two person slots: ``global_orient``
  (F,2,3,3), ``body_pose`` (F,2,21,3,3), ``left_hand_pose`` / ``right_hand_pose`` (F,2,15,3,3),
  ``betas`` (F,2,10), ``file_names`` (F,) ``b"<sample>_<frame>.<ext>"``; rows of several samples in
  any order. A slot whose ``global_orient`` is all zeros or not finite is an absent person [I: the
  DSAG script zero-pads; the writer of these files is not public].

Both are read into one :class:`ExposeSample` per sample: frames sorted by frame id, at most two
persons per frame in detection (= detector score) order, rotations on the 52-joint DSAG layout
(``dsag52``: 0 global orient, 1-21 body, 22-36 left hand, 37-51 right hand; jaw and eyes dropped,
§1.1), in the ExPose camera frame (OpenCV: x right, y down, z forward). Kinect v2 camera space
(x to the sensor's left, y up, z forward, sources.md §1.2) maps to it by :data:`KINECT_TO_EXPOSE`.

Every problem raises an :class:`ExposeError` (a ``ValueError``) naming the file (and sample, row,
key, joint) and the reason.
"""

from __future__ import annotations

import io
import os
import re
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas.xpose import EXPOSE_SAMPLE
from stages.readers.errors import ReaderError

SKELETON = "dsag52"
FRAME = "expose_camera"  # OpenCV camera frame: x right, y down, z forward, metres
NUM_JOINTS = 52
NUM_BETAS = 10
MAX_PERSONS = 2
PARAMS_SUFFIX = "_params.npz"
# (key, joints, first dsag52 index): models_dsag_umcvae.md §1.1 (SMPL-X 55 -> 52, jaw/eyes dropped).
POSE_KEYS = (("global_orient", 1, 0), ("body_pose", 21, 1), ("left_hand_pose", 15, 22), ("right_hand_pose", 15, 37))
ROTATION_TOL = 1e-3  # max |R^T R - I| entry and |det R - 1| accepted as a rotation (float32 fits: ~1e-6)
MAX_MEMBER_BYTES = 1 << 28  # an npz member claiming more (uncompressed) is refused before it is read
H5_KEYS = ("global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "betas", "file_names")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")
# Kinect v2 camera space -> ExPose/OpenCV camera: x_E = -x_K, y_E = -y_K, z_E = z_K (a 180 degree turn
# about the optical axis; both frames are right-handed). [I: derived from sources.md §1.2 and the
# OpenCV convention, models_dsag_umcvae.md §1.2 analysis]
KINECT_TO_EXPOSE = np.diag([-1.0, -1.0, 1.0])

_STEM_RE = re.compile(r"([A-Za-z0-9]+)_([0-9]{1,9})(?:_([0-9]{1,9}))?")
_STEM_HELP = "expected <sample>_<frame> or <sample>_<frame>_<k>, e.g. S001C003P001R001A001_00012_000"


# -- errors -----------------------------------------------------------------------------------------
class ExposeError(ReaderError):
    """An ExPose output cannot be read; the message names the file (sample, key) and the reason."""


class ExposeNameError(ExposeError):
    """A file or image name that is not ``<sample>_<frame>[_<k>]``."""


class ExposeFormatError(ExposeError):
    """The file itself cannot be decoded (not a zip / npy / h5, pickled members, too large)."""


class ExposeKeyError(ExposeError):
    """A required key is missing."""


class ExposeShapeError(ExposeError):
    """A value has the wrong shape or dtype."""


class ExposeValueError(ExposeError):
    """A value is NaN or infinite where a number is required, or a frame id is off the stride."""


class ExposeRotationError(ExposeError):
    """A pose matrix is not a rotation (orthonormality or determinant off by more than ROTATION_TOL)."""


class ExposeDuplicateError(ExposeError):
    """The same frame (or detection) occurs twice in one sample."""


# -- the per-sample record (schema ``schemas.xpose.EXPOSE_SAMPLE``) --------------------------------
@dataclass
class ExposeSample:
    """One sample's ExPose fits: F frames (sorted, unique ids), 2 person slots, NaN where unknown."""

    sample: str
    frame_ids: np.ndarray  # (F,) int64
    rotations: np.ndarray  # (F, 2, 52, 3, 3) float32, dsag52, ExPose camera frame for joint 0
    present: np.ndarray  # (F, 2) bool
    betas: np.ndarray  # (F, 2, 10) float32
    center_px: np.ndarray  # (F, 2, 2) float32: detection box centre, image pixels (NaN: h5 has none)
    transl: np.ndarray  # (F, 2, 3) float32: camera translation, metres
    joints_cam: np.ndarray  # (F, 2, 3) float32: pelvis in the camera frame = joints[0] + transl
    source_files: list[str] = field(default_factory=list)
    layout: str = "npz"
    notes: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(self.frame_ids.shape[0])

    def to_record(self) -> dict[str, Any]:
        """Arrays plus one ``meta`` JSON dict (``schemas.xpose.EXPOSE_SAMPLE``)."""
        return {"frame_ids": self.frame_ids, "rotations": self.rotations, "present": self.present,
                "betas": self.betas, "center_px": self.center_px, "transl": self.transl,
                "joints_cam": self.joints_cam,
                "meta": {"sample": self.sample, "source_files": list(self.source_files), "layout": self.layout,
                         "notes": list(self.notes), "skeleton": SKELETON, "frame": FRAME,
                         "schema": [EXPOSE_SAMPLE.name, EXPOSE_SAMPLE.version]}}

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> "ExposeSample":
        EXPOSE_SAMPLE.validate(record)
        meta = record["meta"]
        return cls(sample=meta["sample"], frame_ids=record["frame_ids"], rotations=record["rotations"],
                   present=record["present"], betas=record["betas"], center_px=record["center_px"],
                   transl=record["transl"], joints_cam=record["joints_cam"],
                   source_files=list(meta["source_files"]), layout=meta["layout"], notes=list(meta["notes"]))


def _empty(frames: int) -> dict[str, np.ndarray]:
    nan = np.float32(np.nan)
    return {"rotations": np.full((frames, MAX_PERSONS, NUM_JOINTS, 3, 3), nan, np.float32),
            "present": np.zeros((frames, MAX_PERSONS), bool),
            "betas": np.full((frames, MAX_PERSONS, NUM_BETAS), nan, np.float32),
            "center_px": np.full((frames, MAX_PERSONS, 2), nan, np.float32),
            "transl": np.full((frames, MAX_PERSONS, 3), nan, np.float32),
            "joints_cam": np.full((frames, MAX_PERSONS, 3), nan, np.float32)}


# -- names ------------------------------------------------------------------------------------------
def _strip_name(name: str) -> str:
    base = os.path.basename(name.replace("\\", "/"))
    if base.endswith(PARAMS_SUFFIX):
        return base[:-len(PARAMS_SUFFIX)]
    root, ext = os.path.splitext(base)
    return root if ext.lower() in IMAGE_EXTENSIONS + (".npz",) else base


def parse_detection_name(name: str | os.PathLike) -> tuple[str, int, int | None]:
    """``"S001C003P001R001A001_00012_003"`` -> ``("S001C003P001R001A001", 12, 3)``; ``k`` is None
    for an image stem. A path, an ``*_params.npz`` name or an image name (.png/.jpg/.jpeg/.bmp) is
    accepted. Raises ``ExposeNameError`` naming the input otherwise."""
    text = os.fspath(name)
    stem = _strip_name(text)
    m = _STEM_RE.fullmatch(stem)
    if m is None:
        raise ExposeNameError(f"{text}: malformed ExPose name {stem!r} ({_STEM_HELP})")
    return m.group(1), int(m.group(2)), None if m.group(3) is None else int(m.group(3))


def parse_image_stem(stem: str | os.PathLike) -> tuple[str, int]:
    """``"<sample>_<frame>"`` (or the detection folder name ``"<sample>_<frame>_<k>"``) ->
    ``(sample, frame_id)``; ``ExposeNameError`` naming the input for anything else."""
    sample, frame, _k = parse_detection_name(stem)
    return sample, frame


# -- npz members --------------------------------------------------------------------------------------
# The header numpy writes, e.g. "{'descr': '<f4', 'fortran_order': False, 'shape': (21, 3, 3), }" + padding;
# parsed with this pattern (fast), anything else with numpy's own header reader.
_NPY_HEADER_RE = re.compile(r"\{'descr': '([<>|=]?[A-Za-z][0-9]*)', 'fortran_order': (True|False), "
                            r"'shape': \(((?:[0-9]+, ?)*[0-9]*)\), \}[ ]*\n")


def _parse_npy(data: bytes, where: str) -> np.ndarray:
    """One ``.npy`` member, as ``np.load(allow_pickle=False)`` reads it, but the header's shape is
    checked against the member's size before anything is allocated."""
    version = tuple(data[6:8])
    if data[:6] != b"\x93NUMPY" or version not in ((1, 0), (2, 0)):
        raise ExposeFormatError(f"{where}: not a .npy member of format 1.0 or 2.0")
    start = 10 if version == (1, 0) else 12
    offset = start + int.from_bytes(data[8:start], "little")
    m = _NPY_HEADER_RE.fullmatch(data[start:offset].decode("latin1"))
    if m is not None:
        dtype, fortran = np.dtype(m.group(1)), m.group(2) == "True"
        shape = tuple(int(v) for v in m.group(3).split(",") if v.strip())
    else:
        fp = io.BytesIO(data)
        np.lib.format.read_magic(fp)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(fp)
        offset = fp.tell()
    if dtype.hasobject:
        raise ExposeFormatError(f"{where}: object (pickled) array refused")
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if count < 0 or count * dtype.itemsize != len(data) - offset:
        raise ExposeFormatError(f"{where}: header says shape {shape} {dtype} ({count * dtype.itemsize} bytes) "
                                f"but the member holds {len(data) - offset} bytes")
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return arr.reshape(shape, order="F" if fortran else "C").copy()


def _load_npz(path: str | os.PathLike, where: str, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The members of ``keys`` that the npz has (others are not decoded, e.g. ``vertices``)."""
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            members = {info.filename[:-4]: info for info in zf.infolist() if info.filename.endswith(".npy")}
            for key in keys:
                info = members.get(key)
                if info is None:
                    continue
                if info.file_size > MAX_MEMBER_BYTES:
                    raise ExposeFormatError(f"{where}: member {key!r} is {info.file_size} bytes "
                                            f"(limit {MAX_MEMBER_BYTES})")
                out[key] = _parse_npy(zf.read(info), f"{where}: key {key!r}")
            out["__members__"] = np.array(sorted(members))
    except ExposeError:
        raise
    except FileNotFoundError:
        raise ExposeFormatError(f"{where}: no such file") from None
    except Exception as e:  # zipfile/zlib/npy-header failures of a corrupted file
        raise ExposeFormatError(f"{where}: not a readable .npz ({type(e).__name__}: {e})") from None
    return out


def _float_array(arr: np.ndarray, where: str, key: str) -> np.ndarray:
    if arr.dtype.kind not in "fiu":
        raise ExposeShapeError(f"{where}: key {key!r} has dtype {arr.dtype}, expected a numeric array")
    return arr.astype(np.float64)


def _pose_matrices(arr: np.ndarray, joints: int, where: str, key: str) -> tuple[np.ndarray, str]:
    """(joints, 3, 3) float64 and ``"matrix"`` / ``"axis_angle"``, from matrices (..., 3, 3) or
    axis-angle (..., 3) or flattened (..., 3 * joints) values."""
    a = _float_array(arr, where, key)
    if a.ndim >= 2 and a.shape[-2:] == (3, 3) and a.size == 9 * joints:
        kind = "matrix"
    elif a.ndim >= 1 and a.shape[-1] in (3, 3 * joints) and a.size == 3 * joints:
        kind = "axis_angle"
    else:
        raise ExposeShapeError(f"{where}: key {key!r} has shape {arr.shape}, expected ({joints}, 3, 3) rotation "
                               f"matrices or {3 * joints} axis-angle values")
    flat = a.reshape(joints, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if bad.any():
        raise ExposeValueError(f"{where}: key {key!r} joint {int(np.argmax(bad))} is not finite (NaN pose)")
    if kind == "matrix":
        return a.reshape(joints, 3, 3), kind
    from stages.geometry.rotations import axis_angle_to_matrix

    return axis_angle_to_matrix(a.reshape(joints, 3)), kind


def _rotation_defects(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(max |R^T R - I| entry, det, not-a-rotation mask) of each (..., 3, 3) matrix."""
    R = np.asarray(R, np.float64)
    with np.errstate(invalid="ignore"):  # NaN matrices (absent slots) count as defects
        ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
        det = np.linalg.det(R)
        return ortho, det, ~((ortho <= ROTATION_TOL) & (np.abs(det - 1.0) <= ROTATION_TOL))


def _vector(arrays: dict, key: str, size: int, where: str, required: bool) -> np.ndarray:
    if key not in arrays:
        if required:
            raise ExposeKeyError(f"{where}: missing key {key!r} (has {', '.join(arrays['__members__']) or 'none'})")
        return np.full(size, np.nan)
    arr = arrays[key]
    a = _float_array(arr, where, key)
    if a.size != size:
        raise ExposeShapeError(f"{where}: key {key!r} has shape {arr.shape}, expected ({size},)")
    a = a.reshape(size)
    if not np.isfinite(a).all():
        raise ExposeValueError(f"{where}: key {key!r} is not finite ({a.tolist()})")
    return a


def read_detection(path: str | os.PathLike, rel: str | None = None) -> dict[str, Any]:
    """One ExPose ``*_params.npz`` (one detected person in one frame image).

    Returns ``sample``, ``frame_id``, ``detection`` (k, or None when the name has none), ``fname``,
    ``rotations`` (52, 3, 3) float32 (dsag52), ``betas`` (10,), ``center_px`` (2,), ``transl`` (3,),
    ``joints_cam`` (3,) = ``joints[0] + transl`` (NaN when a camera key is absent), ``pose_format``
    (``"matrix"`` or ``"axis_angle"``) and ``source`` (``rel`` or the path)."""
    where = rel if rel is not None else os.fspath(path)
    keys = tuple(k for k, _n, _i in POSE_KEYS) + ("betas", "fname", "center", "transl", "joints")
    arrays = _load_npz(path, where, keys)
    # identity: fname (what ExPose writes) or the file name; both when both are there
    base = os.path.basename(os.fspath(path))
    from_file = base.endswith(PARAMS_SUFFIX)
    if "fname" in arrays:
        f = arrays["fname"]
        if f.dtype.kind not in "US" or f.size != 1:
            raise ExposeShapeError(f"{where}: key 'fname' has dtype {f.dtype} shape {f.shape}, expected a 0-d string")
        fname = f.reshape(()).item()
        fname = fname.decode("ascii", "replace") if isinstance(fname, bytes) else str(fname)
        if from_file and base[:-len(PARAMS_SUFFIX)] != fname:
            raise ExposeNameError(f"{where}: fname {fname!r} does not match the file name {base!r}")
    elif from_file:
        fname = base[:-len(PARAMS_SUFFIX)]
    else:
        raise ExposeKeyError(f"{where}: missing key 'fname' and the file name does not end in {PARAMS_SUFFIX}")
    try:
        sample, frame_id, k = parse_detection_name(fname)
    except ExposeNameError as e:
        raise ExposeNameError(f"{where}: {e}") from None
    rotations = np.empty((NUM_JOINTS, 3, 3))
    formats = set()
    for key, joints, first in POSE_KEYS:
        if key not in arrays:
            raise ExposeKeyError(f"{where}: missing key {key!r} (has {', '.join(arrays['__members__']) or 'none'})")
        mats, kind = _pose_matrices(arrays[key], joints, where, key)
        formats.add(kind)
        rotations[first:first + joints] = mats
    ortho, det, bad = _rotation_defects(rotations)
    if bad.any():
        j = int(np.argmax(bad))
        key, _n, first = next(p for p in reversed(POSE_KEYS) if p[2] <= j)
        raise ExposeRotationError(f"{where}: key {key!r} [{j - first}] is not a rotation matrix (max |R^T R - I| = "
                                  f"{ortho[j]:.3g}, det = {det[j]:.4g}; tolerance {ROTATION_TOL})")
    betas = _vector(arrays, "betas", NUM_BETAS, where, required=True)
    center = _vector(arrays, "center", 2, where, required=False)
    transl = _vector(arrays, "transl", 3, where, required=False)
    pelvis = np.full(3, np.nan)
    if "joints" in arrays:
        j = _float_array(arrays["joints"], where, "joints")
        j = j[0] if j.ndim == 3 and j.shape[0] == 1 else j  # a batch axis of 1
        if j.ndim != 2 or j.shape[1] != 3 or j.shape[0] < 1:
            raise ExposeShapeError(f"{where}: key 'joints' has shape {j.shape}, expected (J, 3) with J >= 1")
        if not np.isfinite(j).all():
            raise ExposeValueError(f"{where}: key 'joints' is not finite")
        pelvis = j[0] + transl
    return {"sample": sample, "frame_id": frame_id, "detection": k, "fname": fname,
            "rotations": rotations.astype(np.float32), "betas": betas.astype(np.float32),
            "center_px": center.astype(np.float32), "transl": transl.astype(np.float32),
            "joints_cam": pelvis.astype(np.float32), "pose_format": "+".join(sorted(formats)), "source": where}


# -- grouping ---------------------------------------------------------------------------------------
def group_detections(detections: list[dict[str, Any]]) -> ExposeSample:
    """One sample's detections (``read_detection`` dicts, any order) -> ``ExposeSample``.

    Frames are sorted by id; per frame the first ``MAX_PERSONS`` detections in detection order
    (= detector score order) fill the slots, extras are dropped with a note. Frames without a
    detection are absent from ``frame_ids``."""
    if not detections:
        raise ExposeError("group_detections: no detections given")
    samples = sorted({d["sample"] for d in detections})
    if len(samples) > 1:
        raise ExposeError(f"group_detections: detections of several samples ({', '.join(samples)})")
    sources = [str(d["source"]) for d in detections]
    frame = np.array([d["frame_id"] for d in detections], np.int64)
    det = np.array([-1 if d["detection"] is None else d["detection"] for d in detections], np.int64)
    _, src_rank = np.unique(np.array(sources), return_inverse=True)
    order = np.lexsort((src_rank, det, frame))
    frame, det, src_rank = frame[order], det[order], src_rank[order]
    dup = (np.diff(frame) == 0) & (((np.diff(det) == 0) & (det[1:] >= 0)) | (np.diff(src_rank) == 0))
    if dup.any():
        i = int(np.argmax(dup))
        raise ExposeDuplicateError(f"{samples[0]}: frame {frame[i]} detection {det[i]} occurs twice "
                                   f"({sources[order[i]]}, {sources[order[i + 1]]})")
    frame_ids, first, inverse = np.unique(frame, return_index=True, return_inverse=True)
    rank = np.arange(frame.size) - first[inverse]
    keep = rank < MAX_PERSONS
    notes = []
    for f in np.unique(frame[~keep]):
        dropped = [sources[order[i]] for i in np.flatnonzero((frame == f) & ~keep)]
        notes.append(f"frame {int(f)}: {int((frame == f).sum())} detections, kept the first {MAX_PERSONS}, "
                     f"dropped {', '.join(dropped)}")
    out = _empty(frame_ids.size)
    rows, slots, idx = inverse[keep], rank[keep], order[keep]
    for key in ("rotations", "betas", "center_px", "transl", "joints_cam"):
        out[key][rows, slots] = np.stack([detections[i][key] for i in idx])
    out["present"][rows, slots] = True
    return ExposeSample(sample=samples[0], frame_ids=frame_ids.astype(np.int64), source_files=sorted(sources),
                        layout="npz", notes=notes, **out)


def list_detection_files(folder: str | os.PathLike) -> list[str]:
    """``<stem>_<k>/<stem>_<k>_params.npz`` paths under one sample folder, sorted, ``/``-separated."""
    found = []
    for sub in sorted(os.scandir(folder), key=lambda e: e.name):
        if sub.is_dir():
            for entry in sorted(os.scandir(sub.path), key=lambda e: e.name):
                if entry.name.endswith(PARAMS_SUFFIX) and entry.is_file():
                    found.append(f"{sub.name}/{entry.name}")
    return found


def read_sample_folder(folder: str | os.PathLike, root: str | os.PathLike | None = None) -> ExposeSample:
    """Every detection under ``expose/<sample>/`` grouped into one ``ExposeSample``; paths in
    ``source_files`` are relative to ``root`` (default: the folder's parent). Each detection's
    sample must be the folder's name."""
    folder = os.fspath(folder)
    root = os.path.dirname(os.path.abspath(folder)) if root is None else os.fspath(root)
    name = os.path.basename(os.path.normpath(folder))
    files = list_detection_files(folder)
    if not files:
        raise ExposeError(f"{folder}: no *{PARAMS_SUFFIX} detection files")
    detections = []
    for f in files:
        path = os.path.join(folder, f)
        rel = os.path.relpath(path, root).replace(os.sep, "/")
        d = read_detection(path, rel=rel)
        if d["sample"] != name:
            raise ExposeNameError(f"{rel}: detection of sample {d['sample']!r} in the folder of {name!r}")
        detections.append(d)
    return group_detections(detections)


def merge_samples(parts: list[ExposeSample]) -> ExposeSample:
    """One sample read in several pieces (e.g. split over h5 chunks) -> one, sorted by frame id;
    a frame in two pieces is an ``ExposeDuplicateError``."""
    if not parts:
        raise ExposeError("merge_samples: nothing to merge")
    names = sorted({p.sample for p in parts})
    if len(names) > 1:
        raise ExposeError(f"merge_samples: several samples ({', '.join(names)})")
    ids = np.concatenate([p.frame_ids for p in parts])
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    if (np.diff(ids) == 0).any():
        f = int(ids[1:][np.diff(ids) == 0][0])
        raise ExposeDuplicateError(f"{names[0]}: frame {f} occurs in two pieces "
                                   f"({', '.join(sorted({s for p in parts for s in p.source_files}))})")
    arrays = {k: np.concatenate([getattr(p, k) for p in parts])[order]
              for k in ("rotations", "present", "betas", "center_px", "transl", "joints_cam")}
    layouts = sorted({p.layout for p in parts})
    return ExposeSample(sample=names[0], frame_ids=ids, source_files=sorted({s for p in parts for s in p.source_files}),
                        layout=layouts[0] if len(layouts) == 1 else "+".join(layouts),
                        notes=[n for p in parts for n in p.notes], **arrays)


# -- DSAG-style h5 ----------------------------------------------------------------------------------
def _h5_pose(arr: np.ndarray, rows: int, joints: int, where: str, key: str) -> np.ndarray:
    want = (rows, MAX_PERSONS, joints, 3, 3)
    if arr.dtype.kind not in "fiu" or arr.size != int(np.prod(want)) or arr.shape[:2] != want[:2] \
            or arr.shape[-2:] != (3, 3):
        raise ExposeShapeError(f"{where}: key {key!r} has shape {arr.shape} dtype {arr.dtype}, expected {want} floats")
    return arr.reshape(want).astype(np.float64)


def read_expose_h5(path: str | os.PathLike, rel: str | None = None) -> dict[str, ExposeSample]:
    """A DSAG-style ExPose h5 chunk -> ``{sample: ExposeSample}`` (rows grouped by sample, sorted by
    frame id). Absent slots (``global_orient`` all zero or not finite) are NaN and not ``present``;
    rows with no person are dropped with a note. Present slots must be finite rotations; a frame id
    twice in one sample is an ``ExposeDuplicateError``. ``center_px``, ``transl`` and ``joints_cam``
    are NaN (the layout has no camera)."""
    import h5py

    where = rel if rel is not None else os.fspath(path)
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in H5_KEYS if k not in f]
            if missing:
                raise ExposeKeyError(f"{where}: missing key(s) {', '.join(missing)} (has {', '.join(sorted(f))})")
            raw = {k: f[k][()] for k in H5_KEYS}
    except ExposeError:
        raise
    except Exception as e:  # h5py raises OSError/KeyError/TypeError for damaged files
        raise ExposeFormatError(f"{where}: not a readable h5 file ({type(e).__name__}: {e})") from None
    names_raw = np.asarray(raw["file_names"]).reshape(-1)
    rows = names_raw.size
    if np.asarray(raw["file_names"]).ndim != 1:
        raise ExposeShapeError(f"{where}: key 'file_names' has shape {np.shape(raw['file_names'])}, expected (F,)")
    names = [n.decode("utf-8", "replace") if isinstance(n, bytes) else str(n) for n in names_raw.tolist()]
    poses = {key: _h5_pose(np.asarray(raw[key]), rows, joints, where, key) for key, joints, _ in POSE_KEYS}
    betas = np.asarray(raw["betas"])
    if betas.dtype.kind not in "fiu" or betas.shape != (rows, MAX_PERSONS, NUM_BETAS):
        raise ExposeShapeError(f"{where}: key 'betas' has shape {betas.shape} dtype {betas.dtype}, "
                               f"expected ({rows}, {MAX_PERSONS}, {NUM_BETAS}) floats")
    betas = betas.astype(np.float64)
    go = poses["global_orient"].reshape(rows, MAX_PERSONS, 9)
    present = np.isfinite(go).all(axis=-1) & (go != 0).any(axis=-1)
    rot = np.concatenate([poses[k] for k, _n, _i in POSE_KEYS], axis=2)  # (rows, 2, 52, 3, 3)
    parsed = []
    for i, n in enumerate(names):
        try:
            parsed.append(parse_image_stem(n))
        except ExposeNameError as e:
            raise ExposeNameError(f"{where}: row {i}: {e}") from None
    for what, values in (("pose", rot.reshape(rows, MAX_PERSONS, -1)), ("betas", betas)):
        bad = present & ~np.isfinite(values).all(axis=-1)
        if bad.any():
            r, s = (int(v) for v in np.argwhere(bad)[0])
            if what == "pose":
                joint = int(np.argmax(~np.isfinite(rot[r, s].reshape(NUM_JOINTS, 9)).all(axis=1)))
                detail = f"dsag52 joint {joint} is NaN (NaN pose)"
            else:
                detail = "betas are not finite"
            raise ExposeValueError(f"{where}: row {r} ({names[r]}) slot {s}: {detail}")
    ortho, det, bad = _rotation_defects(rot)
    bad &= present[..., None]
    if bad.any():
        r, s, j = (int(v) for v in np.argwhere(bad)[0])
        raise ExposeRotationError(f"{where}: row {r} ({names[r]}) slot {s}: dsag52 joint {j} is not a rotation "
                                  f"matrix (max |R^T R - I| = {ortho[r, s, j]:.3g}, det = {det[r, s, j]:.4g}; "
                                  f"tolerance {ROTATION_TOL})")
    if rows == 0:
        return {}
    sample_names = np.array([p[0] for p in parsed])
    frames = np.array([p[1] for p in parsed], np.int64)
    uniq, code = np.unique(sample_names, return_inverse=True)
    order = np.lexsort((frames, code))
    out: dict[str, ExposeSample] = {}
    for c, sample in enumerate(uniq.tolist()):
        idx = order[code[order] == c]
        f = frames[idx]
        if (np.diff(f) == 0).any():
            j = int(np.argmax(np.diff(f) == 0))
            raise ExposeDuplicateError(f"{where}: sample {sample} frame {int(f[j])} occurs twice "
                                       f"(rows {int(idx[j])} and {int(idx[j + 1])})")
        empty = ~present[idx].any(axis=1)
        notes = [f"{where}: frame {int(v)}: no person in either slot, dropped" for v in f[empty]]
        idx, f = idx[~empty], f[~empty]
        arrays = _empty(idx.size)
        p = present[idx]
        arrays["present"] = p
        arrays["rotations"] = np.where(p[..., None, None, None], rot[idx], np.nan).astype(np.float32)
        arrays["betas"] = np.where(p[..., None], betas[idx], np.nan).astype(np.float32)
        out[sample] = ExposeSample(sample=sample, frame_ids=f, source_files=[where], layout="h5", notes=notes,
                                   **arrays)
    return out


# -- gaps -------------------------------------------------------------------------------------------
def frame_gaps(sample: ExposeSample | np.ndarray, stride: int) -> list[tuple[int, int]]:
    """Missing runs ``(first, last)`` (inclusive frame ids) of the expected frames 0, stride,
    2 * stride, ... up to the last frame id present. A frame id off that grid is an
    ``ExposeValueError``. Trailing missing frames cannot be seen here (the video length is not known)."""
    if int(stride) != stride or stride < 1:
        raise ValueError(f"frame_gaps: stride must be a positive integer, got {stride!r}")
    stride = int(stride)
    name = sample.sample if isinstance(sample, ExposeSample) else "frame ids"
    ids = np.asarray(sample.frame_ids if isinstance(sample, ExposeSample) else sample, np.int64).reshape(-1)
    if ids.size == 0:
        return []
    off = ids % stride != 0
    if off.any():
        raise ExposeValueError(f"{name}: frame id {int(ids[off][0])} is not a multiple of the stride {stride}")
    missing = np.setdiff1d(np.arange(0, int(ids.max()) + 1, stride), ids)
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) != stride)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [missing.size - 1]])
    return [(int(missing[s]), int(missing[e])) for s, e in zip(starts, ends)]

