"""HumanAct12 readers: the raw Action2Motion ``.npy`` folder and ACTOR's ``humanact12poses.pkl``.

Raw folder (docs: shared/docs/sources.md §2.1): a flat folder of 1191 ``.npy`` files named
``P{pp}G{gg}R{rr}F{ffff}T{tttt}A{aaaa}.npy`` (performer 01-12, group 01-03, repetition 01-04 (ACTOR
calls it "time"), start/end frame in the parent PHSPD recording, 4-digit action code whose first
two digits are the coarse class). Each file holds (T, 24, 3) SMPL joint positions in metres.
The clip length is the array's, never the name's (the arrays can be shorter than F..T).

ACTOR pickle (§2.2): a dict with ``poses`` (list of (T, 72) SMPL axis-angle), ``joints3D`` (list
of (T, 24, 3), the raw arrays), ``y`` (list of ints 0-11 = coarse class - 1) and an unused
``oldposes``. It is opened with the restricted unpickler (``safe_pickle``).

Label ids are zero-based class indices, as both official loaders use them: coarse id = coarse
code - 1 (0-11, equal to ACTOR's ``y``), fine id = the code's rank among the 34 fine codes (0-33,
the index Action2Motion's folder loader gets by sorting the label strings). The codes themselves
are kept in ``source_meta`` (``coarse_code``, ``action_code``).

Frame and rate are not verified by any source (sources.md §2.1, §8): the joints are SMPL joints in
PHSPD camera-2 coordinates offset by a constant; HumanML3D feeds them unchanged into its y-up
pipeline and reports 20 fps, so this reader tags them ``canonical`` (y up, metres) at 20 fps and
says so in ``provenance.notes``.
"""

from __future__ import annotations

import os
import re
from typing import Any, Iterator

import numpy as np

from stages.readers.paths import file_sha256
from schemas.clip import ClipRecord
from stages.geometry.rotations import axis_angle_to_matrix
from stages.readers.errors import ReaderError
from stages.readers.safe_pickle import load_array, load_pickle

SOURCE_RAW = "humanact12"
SOURCE_ACTOR = "humanact12_actor"
SKELETON = "smpl24"
NUM_JOINTS = 24
FPS = 20.0  # [I] sources.md §2.1: HumanML3D reports 20 fps for these arrays; not stated by the authors
FRAME = "canonical"
COARSE_SPACE = "humanact12_coarse"
FINE_SPACE = "humanact12_fine"

# Label names, verbatim (typos included) from EricGuo5513/action-to-motion:utils/paramUtil.py
# (humanact12_coarse_action_enumerator, humanact12_fine_action_enumerator; commit c26019fe).
# sources.md §2.1 lists the same classes, some names shortened. ACTOR's 12 names
# (Mathux/ACTOR:src/datasets/humanact12poses.py humanact12_coarse_action_enumerator) are the
# coarse names indexed from 0.
COARSE_NAMES: dict[int, str] = {
    1: "warm_up", 2: "walk", 3: "run", 4: "jump", 5: "drink", 6: "lift_dumbbell", 7: "sit", 8: "eat",
    9: "turn steering wheel", 10: "phone", 11: "boxing", 12: "throw",
}
FINE_NAMES: dict[int, str] = {
    101: "warm_up_wristankle", 102: "warm_up_pectoral", 103: "warm_up_eblowback",
    104: "warm_up_bodylean_right_arm", 105: "warm_up_bodylean_left_arm", 106: "warm_up_bow_right",
    107: "warm_up_bow_left", 201: "walk", 301: "run", 401: "jump_handsup", 402: "jump_vertical",
    501: "drink_bottle_righthand", 502: "drink_bottle_lefthand", 503: "drink_cup_righthand",
    504: "drink_cup_lefthand", 505: "drink_both_hands", 601: "lift_dumbbell with _right hand",
    602: "lift_dumbbell with _left hand", 603: "Lift dumbells with both hands", 604: "lift_dumbbell over head",
    605: "lift_dumbells with both hands and bend legs", 701: "sit", 801: "eat_finger_right",
    802: "eat_pie or hamburger", 803: "Eat with left hand", 901: "Turn steering wheel",
    1001: "Take out phone, call and put phone back", 1002: "Call with left hand", 1101: "boxing_left_right",
    1102: "boxing_left_upwards", 1103: "boxing_right_upwards", 1104: "boxing_right_left",
    1201: "throw_right_hand", 1202: "throw_both_hands",
}
FINE_CODES: tuple[int, ...] = tuple(sorted(FINE_NAMES))
FINE_ID: dict[int, int] = {code: i for i, code in enumerate(FINE_CODES)}
ACTOR_CLASS_NAMES: tuple[str, ...] = tuple(COARSE_NAMES[c] for c in range(1, 13))

# Field ranges from sources.md §2.1 (checked against the 1191 real names).
PERFORMERS = range(1, 13)
GROUPS = range(1, 4)
REPETITIONS = range(1, 5)

_NAME = re.compile(r"P(\d{2})G(\d{2})R(\d{2})F(\d{4})T(\d{4})A(\d{4})\.npy")
_NAME_HELP = "expected P{pp}G{gg}R{rr}F{ffff}T{tttt}A{aaaa}.npy, e.g. P11G01R02F1812T1847A0402.npy"


class HumanAct12Error(ReaderError):
    """A HumanAct12 file (raw .npy or ACTOR pickle) is malformed; the message names the file."""


class HumanAct12NameError(HumanAct12Error):
    """A raw HumanAct12 file name does not follow the P..G..R..F..T..A.. pattern or its ranges."""


# -- names ------------------------------------------------------------------------------------------
def parse_name(name: str) -> dict[str, Any]:
    """Parse a raw file name (a path is allowed; only its last component is used).

    Returns performer, group, repetition, start_frame, end_frame (PHSPD frame numbers),
    action_code (the 4-digit string), coarse_code (1-12), fine_code (e.g. 402), coarse_id (0-11)
    and fine_id (0-33). Raises ``HumanAct12NameError`` naming the file and the bad field."""
    base = os.path.basename(str(name))
    m = _NAME.fullmatch(base)
    if m is None:
        raise HumanAct12NameError(f"{name}: malformed HumanAct12 file name ({_NAME_HELP})")
    performer, group, repetition, start, end = (int(g) for g in m.groups()[:5])
    action_code = m.group(6)
    fine_code = int(action_code)
    coarse_code = int(action_code[:2])
    checks = (("performer P", performer, PERFORMERS), ("group G", group, GROUPS),
              ("repetition R", repetition, REPETITIONS), ("coarse class (first two digits of A)", coarse_code,
                                                         range(1, 13)))
    for what, value, allowed in checks:
        if value not in allowed:
            raise HumanAct12NameError(f"{name}: {what} is {value}, expected {allowed.start}-{allowed.stop - 1}")
    if fine_code not in FINE_NAMES:
        raise HumanAct12NameError(f"{name}: action code A{action_code} is not one of the 34 HumanAct12 fine "
                                  f"classes")
    if end < start:
        raise HumanAct12NameError(f"{name}: end frame T{end:04d} is before start frame F{start:04d}")
    return {"performer": performer, "group": group, "repetition": repetition, "start_frame": start,
            "end_frame": end, "action_code": action_code, "coarse_code": coarse_code, "fine_code": fine_code,
            "coarse_id": coarse_code - 1, "fine_id": FINE_ID[fine_code]}


def coarse_label(coarse_id: int) -> dict[str, Any]:
    return {"space": COARSE_SPACE, "id": int(coarse_id), "name": COARSE_NAMES[coarse_id + 1]}


def fine_label(fine_code: int) -> dict[str, Any]:
    return {"space": FINE_SPACE, "id": FINE_ID[fine_code], "name": FINE_NAMES[fine_code]}


# -- geometry ---------------------------------------------------------------------------------------
def _valid(joints: np.ndarray) -> np.ndarray:
    """(P, T) bool: every coordinate of the frame is finite."""
    return np.isfinite(joints).all(axis=(-2, -1))


def _check_joints(arr: Any, where: str, cls: type[ReaderError] = HumanAct12Error) -> np.ndarray:
    if not isinstance(arr, np.ndarray):
        raise cls(f"{where}: expected a (T, {NUM_JOINTS}, 3) array, got {type(arr).__name__}")
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise cls(f"{where}: expected shape (T, {NUM_JOINTS}, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise cls(f"{where}: has no frames")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise cls(f"{where}: expected a numeric array, got dtype {arr.dtype}")
    return arr


_FRAME_NOTE = ("axes and frame rate unverified (sources.md §2.1, §8): SMPL joints in PHSPD camera-2 "
               "coordinates plus a constant offset, assumed y-up as HumanML3D uses them; fps 20 inferred")


# -- raw folder -------------------------------------------------------------------------------------
def read_raw_file(path: str | os.PathLike, rel: str | None = None, digest: str | None = None) -> ClipRecord:
    """Read one raw HumanAct12 ``.npy`` into a ``ClipRecord`` (validated).

    ``rel`` is the path relative to the source root (default: the file name); ``digest`` its sha256
    when the caller (the engine's ``SourceFile``) already has it."""
    path = os.fspath(path)
    rel = rel if rel is not None else os.path.basename(path)
    meta = parse_name(path)
    arr = load_array(path)
    if isinstance(arr, dict):
        raise HumanAct12Error(f"{path}: expected a .npy array, got an .npz archive")
    arr = _check_joints(arr, path)
    joints = arr.astype(np.float32)[None]
    frames = int(arr.shape[0])
    name_frames = meta["end_frame"] - meta["start_frame"] + 1
    source_meta = {"subject": meta["performer"], "performer": meta["performer"], "group": meta["group"],
                   "repetition": meta["repetition"], "phspd_start_frame": meta["start_frame"],
                   "phspd_end_frame": meta["end_frame"], "name_frames": name_frames,
                   "action_code": meta["action_code"], "coarse_code": meta["coarse_code"],
                   "fine_code": meta["fine_code"], "source_dtype": str(arr.dtype)}
    notes = [_FRAME_NOTE]
    if frames != name_frames:
        notes.append(f"array has {frames} frames, the name's F..T range {name_frames}; the array length is used")
    record = ClipRecord(
        clip_id=os.path.splitext(os.path.basename(path))[0], source=SOURCE_RAW, fps=FPS, skeleton=SKELETON,
        joints=joints, valid=_valid(joints), frame=FRAME, source_meta=source_meta,
        labels=[coarse_label(meta["coarse_id"]), fine_label(meta["fine_code"])],
        provenance={"path": rel.replace(os.sep, "/"), "digest": digest or file_sha256(path),
                    "frame_range": [0, frames], "notes": notes})
    return record.validate()


class HumanAct12Folder:
    """The raw release folder: every ``*.npy`` directly inside ``root``, in sorted order (as
    Action2Motion and ACTOR list it). Other files are ignored. ``len``, ``names``, ``read(i)``,
    ``read_name(name)``, ``[i]`` and iteration; file names are parsed when read."""

    def __init__(self, root: str | os.PathLike):
        self.root = os.fspath(root)
        if not os.path.isdir(self.root):
            raise HumanAct12Error(f"{self.root}: not a folder (expected the raw HumanAct12 .npy folder)")
        self.names: list[str] = sorted(n for n in os.listdir(self.root)
                                       if n.endswith(".npy") and os.path.isfile(os.path.join(self.root, n)))

    def __len__(self) -> int:
        return len(self.names)

    def read(self, index: int) -> ClipRecord:
        return self.read_name(self.names[index])

    def read_name(self, name: str) -> ClipRecord:
        return read_raw_file(os.path.join(self.root, name), rel=name)

    __getitem__ = read

    def __iter__(self) -> Iterator[ClipRecord]:
        for name in self.names:
            yield self.read_name(name)


# -- ACTOR pickle -----------------------------------------------------------------------------------
ACTOR_KEYS = ("poses", "joints3D", "y")


class HumanAct12Poses:
    """ACTOR's ``humanact12poses.pkl`` (restricted unpickler), one ``ClipRecord`` per entry.

    The file is checked as a whole on open (dict, the three keys, lists of equal length); each
    entry's shapes and label are checked when it is read. Entry order is ACTOR's: the raw files
    in sorted order minus those whose SMPL fit did not match, so entries carry no file names;
    clip ids are ``humanact12poses_{index:04d}``."""

    def __init__(self, path: str | os.PathLike, rel: str | None = None, digest: str | None = None):
        self.path = os.fspath(path)
        self.rel = (rel if rel is not None else os.path.basename(self.path)).replace(os.sep, "/")
        data = load_pickle(self.path)
        if not isinstance(data, dict):
            raise HumanAct12Error(f"{self.path}: expected a pickled dict with keys {', '.join(ACTOR_KEYS)}, "
                                  f"got {type(data).__name__}")
        missing = [k for k in ACTOR_KEYS if k not in data]
        if missing:
            raise HumanAct12Error(f"{self.path}: missing key(s) {', '.join(missing)} (has: "
                                  f"{', '.join(sorted(map(str, data)))})")
        for key in ACTOR_KEYS:
            if not isinstance(data[key], (list, tuple)):
                raise HumanAct12Error(f"{self.path}: key {key!r} must be a list, got {type(data[key]).__name__}")
        lengths = {k: len(data[k]) for k in ACTOR_KEYS}
        if len(set(lengths.values())) != 1:
            raise HumanAct12Error(f"{self.path}: lists differ in length: "
                                  + ", ".join(f"{k}={n}" for k, n in lengths.items()))
        self._poses = data["poses"]
        self._joints = data["joints3D"]
        self._y = data["y"]
        self.extra_keys = sorted(str(k) for k in data if k not in ACTOR_KEYS)
        self.digest = digest or file_sha256(self.path)

    def __len__(self) -> int:
        return len(self._y)

    def read(self, index: int) -> ClipRecord:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"{self.path}: entry {index} out of range (0..{n - 1})")
        index %= n
        where = f"{self.path}: entry {index}"
        poses = self._poses[index]
        if not isinstance(poses, np.ndarray) or poses.ndim != 2 or poses.shape[1] != 3 * NUM_JOINTS:
            shape = poses.shape if isinstance(poses, np.ndarray) else type(poses).__name__
            raise HumanAct12Error(f"{where}: 'poses' must be a (T, 72) array, got {shape}")
        joints3d = _check_joints(self._joints[index], f"{where}: 'joints3D'")
        if poses.shape[0] != joints3d.shape[0]:
            raise HumanAct12Error(f"{where}: 'poses' has {poses.shape[0]} frames but 'joints3D' has "
                                  f"{joints3d.shape[0]}")
        y = self._y[index]
        if isinstance(y, np.ndarray) and y.ndim == 0:
            y = y.item()
        if isinstance(y, (bool, np.bool_)) or not isinstance(y, (int, np.integer)) or not 0 <= int(y) < 12:
            raise HumanAct12Error(f"{where}: 'y' must be an int 0-11 (coarse class - 1), got {y!r}")
        y = int(y)
        frames = int(poses.shape[0])
        axis_angle = poses.astype(np.float64).reshape(frames, NUM_JOINTS, 3)
        joints = joints3d.astype(np.float32)[None]
        record = ClipRecord(
            clip_id=f"humanact12poses_{index:04d}", source=SOURCE_ACTOR, fps=FPS, skeleton=SKELETON,
            joints=joints, valid=_valid(joints) & np.isfinite(axis_angle).all(axis=(-2, -1))[None], frame=FRAME,
            source_meta={"index": index, "actor_y": y, "coarse_code": y + 1},
            labels=[coarse_label(y)],
            provenance={"path": self.rel, "digest": self.digest, "frame_range": [0, frames],
                        "notes": [_FRAME_NOTE, "rotations: SMPL axis-angle 'poses' via Rodrigues; the raw "
                                               "axis-angle is kept in channel 'axis_angle'"]},
            rotations=axis_angle_to_matrix(axis_angle).astype(np.float32)[None],
            channels={"axis_angle": axis_angle.astype(np.float32)[None]})
        return record.validate()

    __getitem__ = read

    def __iter__(self) -> Iterator[ClipRecord]:
        for i in range(len(self)):
            yield self.read(i)


def read_actor_pickle(path: str | os.PathLike, index: int | None = None) -> ClipRecord | list[ClipRecord]:
    """One entry of ``humanact12poses.pkl`` (``index`` given) or all of them."""
    poses = HumanAct12Poses(path)
    return poses.read(index) if index is not None else list(poses)
