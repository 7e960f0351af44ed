"""Human3.6M 3D joint positions: the official ``D3_Positions`` CDF files and VideoPose3D's
``data_3d_h36m.npz`` (sources.md §5.2).

* :func:`read_d3_positions` - ``S*/MyPoseFeatures/D3_Positions/<Action>[ <n>].cdf`` (cdflib; CDF
  variable ``Pose`` (1, N, 96), 32 joints x 3 in mm, world coordinates, 50 Hz), or the MATLAB copy
  ``<Action>[ <n>].cdf.mat`` that VideoPose3D's ``convert_cdf_to_mat.m`` writes (``data`` = the
  1x1 cell ``cdfread`` returns, holding the (N, 96) matrix).
* :class:`VideoPose3DPositions` - ``positions_3d = {subject: {action: (N, 32, 3) float32 m}}``,
  a pickled dict inside the npz, opened with the restricted unpickler (``safe_pickle``).

Frame. The Human3.6M world is the capture room's: z up, millimetres. The records are tagged
``"z_up"`` (whose transform to canonical is a -90 degree rotation about x) and are in metres. With
that transform the expmap reader's internal axes (y up, toes +z, left +x) and this world differ by
a rotation about the vertical and a translation only [I: the expmap files' world is their first
frame's root frame, so no fixed relation exists; the synthetic writer uses internal -> world =
(x, y, z) -> (x, -z, y)].

File names and subactions. Each subject performed every action twice. The two files of an action
are named ``<Action>`` (no number) and ``<Action> <n>``, or ``<Action> <n>`` and ``<Action> <m>``;
the number is a take number, *not* the subaction. The official ``metadata.xml`` mapping table
assigns (action, subaction 1|2) to a file name per subject, e.g. for S1 ``Walking 1`` is
subaction 1 and ``Walking`` subaction 2, but ``Eating 2`` is subaction 1 and ``Eating``
subaction 2, and for S5 ``SittingDown`` is subaction 1 and ``SittingDown 1`` subaction 2.
:data:`TAKES` transcribes that table for the seven public subjects [S: anibali/h36m-fetch's
copy of metadata.xml as transcribed in third-party code; the 30 names per subject also match
VideoPose3D's keys]. Clip ids are ``<subject>_<action>_<subaction>`` with the expmap reader's
lowercase actions (``S1/.../Eating 2.cdf`` -> ``S1_eating_1``), so the same take has the same id
in the three readers [I: that the expmap files' ``_1``/``_2`` are these subactions]. A name the
table does not list is refused rather than guessed.

S1 spells two actions ``TakingPhoto`` and ``WalkingDog``; the other subjects ``Photo`` and
``WalkDog``. VideoPose3D renames the first spelling to the second (its "consistent naming
convention") and drops S11's ``Directions`` file (subaction 2; "corrupted video"). Both spellings
map to ``takingphoto`` / ``walkingdog``.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import zipfile
from typing import Any, Iterator

import numpy as np

from schemas.clip import ClipRecord
from stages.readers.errors import ReaderError
from stages.readers.h36m import ACTIONS, FPS, LABEL_SPACE, NUM_JOINTS, SKELETON, subject_split

__all__ = [
    "H36MPositionsError", "D3_SOURCE", "VIDEOPOSE3D_SOURCE", "FRAME", "TAKES", "VIDEOPOSE3D_DROPPED",
    "parse_take", "parse_d3_name", "d3_file_stem", "videopose3d_key", "read_d3_positions", "VideoPose3DPositions",
]

D3_SOURCE = "h36m_d3"
VIDEOPOSE3D_SOURCE = "h36m_videopose3d"
FRAME = "z_up"
VIDEOPOSE3D_MEMBER = "positions_3d.npy"

# File-name spelling of each action (sources.md §5.2; S1 differs, see _S1_SPELLING).
_FILE_BASE = {
    "directions": "Directions", "discussion": "Discussion", "eating": "Eating", "greeting": "Greeting",
    "phoning": "Phoning", "posing": "Posing", "purchases": "Purchases", "sitting": "Sitting",
    "sittingdown": "SittingDown", "smoking": "Smoking", "takingphoto": "Photo", "waiting": "Waiting",
    "walking": "Walking", "walkingdog": "WalkDog", "walkingtogether": "WalkTogether"}
_S1_SPELLING = {"takingphoto": "TakingPhoto", "walkingdog": "WalkingDog"}
_BASE_TO_ACTION = {**{v: k for k, v in _FILE_BASE.items()}, **{v: k for k, v in _S1_SPELLING.items()}}

# metadata.xml "mapping" table (see the module docstring): per subject, in ACTIONS order, the take
# numbers in the file names of subaction 1 and subaction 2; 0 = the file without a number.
_TAKE_TABLE = {
    #        directions  discussion  eating  greeting  phoning  posing  purchases  sitting
    #        sittingdown  smoking  takingphoto  waiting  walking  walkingdog  walkingtogether
    "S1": ((1, 0), (1, 0), (2, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 2),
           (2, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0)),
    "S5": ((1, 2), (2, 3), (1, 0), (1, 2), (1, 0), (1, 0), (1, 0), (1, 0),
           (0, 1), (1, 0), (0, 2), (1, 2), (1, 0), (1, 0), (1, 0)),
    "S6": ((1, 0), (1, 0), (1, 2), (1, 0), (1, 0), (2, 0), (1, 0), (1, 2),
           (1, 0), (1, 0), (0, 1), (3, 0), (1, 0), (1, 0), (1, 0)),
    "S7": ((1, 0), (1, 0), (1, 0), (1, 0), (2, 0), (1, 0), (1, 0), (1, 0),
           (0, 1), (1, 0), (0, 1), (1, 2), (1, 2), (1, 0), (1, 0)),
    "S8": ((1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0),
           (0, 1), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 2)),
    "S9": ((1, 0), (1, 2), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0),
           (0, 1), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0)),
    "S11": ((1, 0), (1, 2), (1, 0), (2, 0), (3, 2), (1, 0), (1, 0), (1, 0),
            (0, 1), (2, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0)),
}
# subject -> action -> (number of subaction 1's file, of subaction 2's), None = no number
TAKES: dict[str, dict[str, tuple[int | None, int | None]]] = {
    subject: {action: tuple(n or None for n in pair) for action, pair in zip(ACTIONS, pairs, strict=True)}
    for subject, pairs in _TAKE_TABLE.items()}
# VideoPose3D's prepare_data_h36m.py skips S11 "Directions" (the file without a number).
VIDEOPOSE3D_DROPPED = (("S11", "directions", 2),)

_STEM_RE = re.compile(r"^([A-Za-z]+)(?: ([1-9]\d*))?$")
# Plausibility bounds on |coordinate|: a body in a capture room, never all within 5 cm of the
# origin, never 50 m away. Catches a file in the other unit instead of a silent 1000x error.
_MIN_EXTENT_M, _MAX_EXTENT_M = 0.05, 50.0


class H36MPositionsError(ReaderError):
    """A D3_Positions or VideoPose3D file is malformed (message: file, entry or variable, reason)."""


# --------------------------------------------------------------------------------------------------
# names
# --------------------------------------------------------------------------------------------------

def _subaction(subject: str, action: str, number: int | None, where: str) -> int:
    if subject not in TAKES:
        raise H36MPositionsError(f"{where}: subject {subject!r} has no official sequence table "
                                 f"(known: {', '.join(TAKES)})")
    takes = TAKES[subject][action]
    if number not in takes:
        names = " and ".join(repr(d3_file_stem(subject, action, s)) for s in (1, 2))
        raise H36MPositionsError(f"{where}: not one of {subject}'s two {action} files ({names})")
    return takes.index(number) + 1


def parse_take(subject: str, stem: str, where: str | None = None) -> dict:
    """A subject's file stem or VideoPose3D key (``"S1"``, ``"Photo 1"``) -> subject, action,
    subaction, file_action; :class:`H36MPositionsError` (naming ``where``) if the official
    table does not list it."""
    where = f"{subject}/{stem}" if where is None else where
    m = _STEM_RE.match(stem)
    if m is None or m.group(1) not in _BASE_TO_ACTION:
        raise H36MPositionsError(f"{where}: {stem!r} is not '<Action>' or '<Action> <n>' with a Human3.6M "
                                 f"action ({', '.join(sorted(_BASE_TO_ACTION))})")
    action = _BASE_TO_ACTION[m.group(1)]
    number = int(m.group(2)) if m.group(2) else None
    return {"subject": subject, "action": action, "subaction": _subaction(subject, action, number, where),
            "file_action": stem}


def parse_d3_name(rel: str | os.PathLike) -> dict:
    """``".../S1/MyPoseFeatures/D3_Positions/Eating 2.cdf"`` (the last four path parts are used;
    ``.cdf.mat`` too) -> ``{"subject": "S1", "action": "eating", "subaction": 1,
    "file_action": "Eating 2"}``. Raises :class:`H36MPositionsError` for another layout, an
    unknown action or a name the official table does not list."""
    rel = os.fspath(rel)
    parts = rel.replace("\\", "/").split("/")
    where = rel
    if (len(parts) < 4 or not re.fullmatch(r"S\d+", parts[-4]) or parts[-3:-1] != ["MyPoseFeatures", "D3_Positions"]):
        raise H36MPositionsError(f"{where}: path is not S<n>/MyPoseFeatures/D3_Positions/<Action>[ <n>].cdf")
    name = parts[-1]
    for ext in (".cdf.mat", ".cdf"):
        if name.endswith(ext):
            return parse_take(parts[-4], name[: -len(ext)], where)
    raise H36MPositionsError(f"{where}: file name does not end in .cdf or .cdf.mat")


def d3_file_stem(subject: str, action: str, subaction: int) -> str:
    """The official file stem of a take, e.g. ``("S1", "eating", 1)`` -> ``"Eating 2"``,
    ``("S1", "takingphoto", 2)`` -> ``"TakingPhoto"``. KeyError/ValueError for unknown input."""
    if subaction not in (1, 2):
        raise ValueError(f"subaction must be 1 or 2, got {subaction!r}")
    number = TAKES[subject][action][subaction - 1]
    base = _S1_SPELLING.get(action, _FILE_BASE[action]) if subject == "S1" else _FILE_BASE[action]
    return base if number is None else f"{base} {number}"


def videopose3d_key(subject: str, action: str, subaction: int) -> str:
    """The action key VideoPose3D stores a take under (its renames applied: ``Photo``, ``WalkDog``)."""
    stem = d3_file_stem(subject, action, subaction)
    number = stem.rpartition(" ")[2] if " " in stem else None
    return _FILE_BASE[action] if number is None else f"{_FILE_BASE[action]} {number}"


def _label(action: str) -> dict:
    return {"space": LABEL_SPACE, "id": ACTIONS.index(action), "name": action}


def _split_or_none(subject: str) -> str | None:
    try:
        return subject_split(subject)
    except KeyError:
        return None


# --------------------------------------------------------------------------------------------------
# arrays -> record
# --------------------------------------------------------------------------------------------------

def _check_extent(joints_m: np.ndarray, where: str, unit: str) -> None:
    finite = joints_m[np.isfinite(joints_m)]
    if finite.size == 0:
        raise H36MPositionsError(f"{where}: no finite coordinate")
    extent = float(np.abs(finite).max())
    if not _MIN_EXTENT_M <= extent <= _MAX_EXTENT_M:
        raise H36MPositionsError(f"{where}: largest |coordinate| is {extent * (1000.0 if unit == 'mm' else 1.0):g} "
                                 f"{unit}, implausible for a body in {unit} (wrong unit?)")


def _record(meta: dict, joints_m: np.ndarray, source: str, provenance: dict) -> ClipRecord:
    n = joints_m.shape[0]
    joints = joints_m.astype(np.float32)[None]
    valid = np.isfinite(joints).all(axis=(-2, -1))
    notes = list(provenance.pop("notes"))
    if not valid.all():
        notes.append(f"{int((~valid).sum())} frame(s) with non-finite coordinates marked invalid")
    return ClipRecord(
        clip_id=f"{meta['subject']}_{meta['action']}_{meta['subaction']}", source=source, fps=FPS,
        skeleton=SKELETON, joints=joints, valid=valid, frame=FRAME,
        source_meta=dict(meta, split=_split_or_none(meta["subject"])), labels=[_label(meta["action"])],
        provenance=dict(provenance, frame_range=[0, n], notes=notes)).validate()


_WORLD_NOTE = "Human3.6M world coordinates (capture room, z up), converted from mm to metres"


# --------------------------------------------------------------------------------------------------
# D3_Positions
# --------------------------------------------------------------------------------------------------

def _pose_from_cdf(path: str, where: str) -> np.ndarray:
    import cdflib

    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic not in (b"\xcd\xf3\x00\x01", b"\xcd\xf2\x60\x02", b"\x00\x00\xff\xff"):
        raise H36MPositionsError(f"{where}: not a CDF file (magic bytes {magic.hex() or 'none'})")
    try:
        with cdflib.CDF(os.path.abspath(path)) as cdf:
            info = cdf.cdf_info()
            names = list(info.zVariables) + list(info.rVariables)
            if "Pose" not in names:
                raise H36MPositionsError(f"{where}: CDF variable 'Pose' missing (has: {', '.join(names) or 'none'})")
            pose = cdf.varget("Pose")
    except H36MPositionsError:
        raise
    except Exception as exc:  # cdflib raises OSError/ValueError/struct.error/... on damaged files
        raise H36MPositionsError(f"{where}: unreadable CDF ({type(exc).__name__}: {exc})") from None
    pose = np.asarray(pose)
    if pose.ndim != 3 or pose.shape[0] != 1 or pose.shape[2] != 3 * NUM_JOINTS or pose.shape[1] == 0:
        raise H36MPositionsError(f"{where}: variable 'Pose': expected shape (1, N, {3 * NUM_JOINTS}) with N >= 1, "
                                 f"got {pose.shape}")
    return pose[0]


def _pose_from_mat(path: str, where: str) -> np.ndarray:
    import scipy.io

    try:
        mat = scipy.io.loadmat(path)
    except NotImplementedError as exc:  # MATLAB v7.3 (HDF5) files
        raise H36MPositionsError(f"{where}: unsupported MATLAB file ({exc})") from None
    except Exception as exc:  # scipy raises ValueError/TypeError/OSError/... on damaged files
        raise H36MPositionsError(f"{where}: unreadable MATLAB file ({type(exc).__name__}: {exc})") from None
    if "data" not in mat:
        keys = sorted(k for k in mat if not k.startswith("__"))
        raise H36MPositionsError(f"{where}: MATLAB variable 'data' missing (has: {', '.join(keys) or 'none'})")
    cell = mat["data"]
    if isinstance(cell, np.ndarray) and cell.dtype == object and cell.shape == (1, 1):
        cell = cell[0, 0]
    pose = np.asarray(cell)
    if pose.ndim != 2 or pose.shape[1] != 3 * NUM_JOINTS or pose.shape[0] == 0:
        raise H36MPositionsError(f"{where}: variable 'data': expected a 1x1 cell holding an (N, {3 * NUM_JOINTS}) "
                                 f"matrix with N >= 1, got {pose.shape}")
    return pose


def read_d3_positions(path: str | os.PathLike, root: str | os.PathLike | None = None) -> ClipRecord:
    """Read one D3_Positions ``.cdf`` (or ``.cdf.mat``) file into a ClipRecord: one actor,
    ``h36m32``, 50 fps, frame ``z_up``, metres. ``root`` (default: the folder holding ``S<n>/``)
    only sets ``provenance.path``. Raises :class:`H36MPositionsError` naming the file and why."""
    path = os.fspath(path)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(path))))) \
        if root is None else os.fspath(root)
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root)).replace(os.sep, "/")
    meta = parse_d3_name(rel if rel.count("/") >= 3 else os.path.abspath(path))
    try:
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
    except OSError as exc:
        raise H36MPositionsError(f"{rel}: cannot open: {exc.strerror or exc}") from None
    is_mat = path.endswith(".cdf.mat")
    pose = _pose_from_mat(path, rel) if is_mat else _pose_from_cdf(path, rel)
    if not np.issubdtype(pose.dtype, np.floating) and not np.issubdtype(pose.dtype, np.integer):
        raise H36MPositionsError(f"{rel}: positions must be numeric, got dtype {pose.dtype}")
    joints_m = pose.astype(np.float64).reshape(-1, NUM_JOINTS, 3) / 1000.0
    _check_extent(joints_m, rel, "mm")
    notes = [_WORLD_NOTE, f"subaction {meta['subaction']} of {meta['subject']} {meta['action']} is the file "
             f"{meta['file_action']!r} in the official Human3.6M sequence table"]
    if is_mat:
        notes.append("read from the MATLAB copy (cdfread cell 'data') of the CDF file")
    return _record(meta, joints_m, D3_SOURCE, {"path": rel, "digest": digest, "notes": notes})


# --------------------------------------------------------------------------------------------------
# VideoPose3D
# --------------------------------------------------------------------------------------------------

def _unpickle_npy_member(raw: bytes, where: str) -> Any:
    """A pickled ``.npy`` member (dtype object) through the restricted unpickler, never np.load."""
    from numpy.lib import format as npy_format

    from stages.readers.safe_pickle import loads_pickle

    buf = io.BytesIO(raw)
    try:
        version = npy_format.read_magic(buf)
        read_header = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}
        if version not in read_header:
            raise ValueError(f"unsupported .npy version {version}")
        shape, _, dtype = read_header[version](buf)
    except ValueError as exc:
        raise H36MPositionsError(f"{where}: not a .npy member ({exc})") from None
    if not dtype.hasobject or shape != ():
        raise H36MPositionsError(f"{where}: expected a pickled dict (a 0-d object array), got dtype {dtype} "
                                 f"shape {shape}")
    obj = loads_pickle(raw[buf.tell():], where)
    if isinstance(obj, np.ndarray) and obj.shape == () and obj.dtype == object:
        obj = obj.item()
    return obj


class VideoPose3DPositions:
    """VideoPose3D's ``data_3d_h36m.npz``: one ClipRecord per ``positions_3d[subject][action]``.

    The whole structure (dict of dicts, names) is checked on open; each array when it is read.
    Clips are ordered by clip id (``S1_directions_1``, ...), the same ids :func:`read_d3_positions`
    gives; ``read`` takes that index or the id."""

    def __init__(self, path: str | os.PathLike, root: str | os.PathLike | None = None):
        self.path = os.fspath(path)
        root = os.path.dirname(os.path.abspath(self.path)) if root is None else os.fspath(root)
        self.rel = os.path.relpath(os.path.abspath(self.path), os.path.abspath(root)).replace(os.sep, "/")
        try:
            with open(self.path, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise H36MPositionsError(f"{self.rel}: cannot open: {exc.strerror or exc}") from None
        self.digest = hashlib.sha256(data).hexdigest()
        where = f"{self.rel}: {VIDEOPOSE3D_MEMBER}"
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                if VIDEOPOSE3D_MEMBER not in zf.namelist():
                    raise H36MPositionsError(f"{self.rel}: member {VIDEOPOSE3D_MEMBER} missing (has: "
                                             f"{', '.join(sorted(zf.namelist())) or 'none'})")
                raw = zf.read(VIDEOPOSE3D_MEMBER)
        except H36MPositionsError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError) as exc:
            raise H36MPositionsError(f"{self.rel}: not a readable .npz archive ({type(exc).__name__}: {exc})") from None
        self._data = _unpickle_npy_member(raw, where)
        self._entries = self._index(where)
        self.clip_ids = [clip_id for clip_id, _ in self._entries]

    def _index(self, where: str) -> list[tuple[str, dict]]:
        if not isinstance(self._data, dict):
            raise H36MPositionsError(f"{where}: expected a dict {{subject: {{action: array}}}}, got "
                                     f"{type(self._data).__name__}")
        entries: dict[str, dict] = {}
        for subject, actions in self._data.items():
            if not isinstance(subject, str) or not re.fullmatch(r"S\d+", subject):
                raise H36MPositionsError(f"{where}: key {subject!r} is not a subject 'S<n>'")
            if not isinstance(actions, dict):
                raise H36MPositionsError(f"{where}[{subject!r}]: expected a dict of actions, got "
                                         f"{type(actions).__name__}")
            for key in actions:
                entry = f"{where}[{subject!r}][{key!r}]"
                if not isinstance(key, str):
                    raise H36MPositionsError(f"{entry}: action key must be a string")
                meta = parse_take(subject, key, entry)
                meta = dict(meta, file_action=d3_file_stem(subject, meta["action"], meta["subaction"]),
                            videopose3d_key=key)
                clip_id = f"{subject}_{meta['action']}_{meta['subaction']}"
                if clip_id in entries:
                    raise H36MPositionsError(f"{entry}: same take as [{entries[clip_id]['videopose3d_key']!r}] "
                                             f"(both {clip_id})")
                entries[clip_id] = meta
        return sorted(entries.items())

    def __len__(self) -> int:
        return len(self._entries)

    def read(self, index: int | str) -> ClipRecord:
        """The clip at ``index`` (0-based, in clip-id order) or with that clip id."""
        if isinstance(index, str):
            if index not in self.clip_ids:
                raise KeyError(f"{self.rel}: no clip {index!r}")
            index = self.clip_ids.index(index)
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"{self.rel}: clip {index} out of range (0..{n - 1})")
        _, meta = self._entries[index]
        subject, key = meta["subject"], meta["videopose3d_key"]
        entry = f"{self.rel}: {VIDEOPOSE3D_MEMBER}[{subject!r}][{key!r}]"
        arr = self._data[subject][key]
        if (not isinstance(arr, np.ndarray) or arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3)
                or arr.shape[0] == 0 or not np.issubdtype(arr.dtype, np.floating)):
            what = f"{arr.dtype} array {arr.shape}" if isinstance(arr, np.ndarray) else type(arr).__name__
            raise H36MPositionsError(f"{entry}: expected an (N, {NUM_JOINTS}, 3) float array with N >= 1, got {what}")
        joints_m = arr.astype(np.float64)
        _check_extent(joints_m, entry, "m")
        notes = [f"entry positions_3d[{subject!r}][{key!r}]; Human3.6M world coordinates (capture room, z up), "
                 f"metres, as VideoPose3D stores them (D3_Positions / 1000, float32)",
                 "VideoPose3D renames TakingPhoto -> Photo and WalkingDog -> WalkDog (mapped back to takingphoto, "
                 "walkingdog) and drops S11 'Directions' (subaction 2)"]
        return _record(dict(meta), joints_m, VIDEOPOSE3D_SOURCE,
                       {"path": self.rel, "digest": self.digest, "notes": notes})

    __getitem__ = read

    def __iter__(self) -> Iterator[ClipRecord]:
        for i in range(len(self)):
            yield self.read(i)
