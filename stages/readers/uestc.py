"""UESTC as processed by ACTOR (docs: shared/docs/sources.md §3, §6.6).

Layout of the source root (``data/uestc`` in ACTOR)::

    vibe_cache_refined.pkl     dict of lists, one entry per video in names.txt order:
                               pose (T, 72) SMPL axis-angle, joints3d (T, 49, 3) SPIN-49,
                               orig_cam (T, 4) = [sx, sy, tx, ty]; also pred_cam, betas, bboxes,
                               frame_ids (not needed here; frame_ids is used for provenance)
    info/names.txt             25,600 lines like a13_d3_p102_c1_color.avi
    info/num_frames_min.txt    one int per line, same order
    info/action_classes.txt    40 lines, the class names (zero-based by line)

What the reader does per video, following ACTOR's loader (Mathux/ACTOR:src/datasets/uestc.py, as
described in sources.md §3.3):

1. parse the name: action 0-39 (zero-based), view (d) 1-8, subject 1-118, side (c) 1-2;
2. translation from ``orig_cam``: x = tx, y = ty, z = f / (0.5 * S * |sx|) with S = 540 and
   f = 500 (this is ACTOR's "best z" ratio f * h3d / h2d of the joints' 3-D and projected 2-D
   bounding-box diagonals, which reduces to that closed form), made relative to the first frame;
3. side-2 videos: rotate joints and translation about +y by -view * pi/4 to the frontal view;
   side-2 view 8 (a moving camera) is dropped: listed in ``dropped`` / ``report()``, not an error;
4. joints += translation; keep the 18 action2motion joints of SPIN-49 (or all 49 with
   ``joint_set="spin49"``);
5. length = min(num_frames_min, VIBE frames).

The translation is stored as ``root``. SMPL rotations are not part of the record (the clip schema
ties the rotation count to the joint count, 24 != 18); ``smpl_rotations(i)`` returns them with the
same frontal rotation applied to the global orientation.

Unverified (sources.md §3.4, §8): the frame rate (not stated; ``fps`` defaults to 30, the Kinect v2
rate) and the axes (VIBE's camera frame; tagged ``canonical`` with a note).
"""

from __future__ import annotations

import math
import os
import re
from typing import Any, Iterator

import numpy as np

from stages.readers.paths import file_sha256
from schemas.clip import ClipRecord
from stages.geometry.rotations import axis_angle_to_matrix
from stages.readers.errors import ReaderError
from stages.readers.safe_pickle import load_pickle

SOURCE = "uestc"
LABEL_SPACE = "uestc"
PICKLE = "vibe_cache_refined.pkl"
NAMES = "info/names.txt"
NUM_FRAMES = "info/num_frames_min.txt"
CLASSES = "info/action_classes.txt"
FPS = 30.0  # [I] not stated by any source (sources.md §3.3 step 9); Kinect v2 records at 30 fps
FRAME = "canonical"
IMG_SIZE = 540  # ACTOR's get_z: image size and focal length of the weak-to-perspective step
FOCAL_LENGTH = 500.0

NUM_ACTIONS = 40
VIEWS = range(1, 9)
SUBJECTS = range(1, 119)
SIDES = range(1, 3)
DROPPED_VIEW_SIDE = (8, 2)  # (view, side): the moving camera, dropped by ACTOR

# The 51 training subjects (sources.md §3.2; Mathux/ACTOR:src/datasets/uestc.py _tr_subjects).
TRAIN_SUBJECTS: tuple[int, ...] = (
    1, 2, 6, 12, 13, 16, 21, 24, 28, 29, 30, 31, 33, 35, 39, 41, 42, 45, 47, 50, 52, 54, 55, 57, 59, 61, 63, 64,
    67, 69, 70, 71, 73, 77, 81, 84, 86, 87, 88, 90, 91, 93, 96, 99, 102, 103, 104, 107, 108, 112, 113)
TEST_SUBJECTS: tuple[int, ...] = tuple(s for s in SUBJECTS if s not in TRAIN_SUBJECTS)

# SPIN-49 -> action2motion 18 joints, in the order taken (sources.md §6.6).
A2M18_FROM_SPIN49: tuple[int, ...] = (8, 1, 2, 3, 4, 5, 6, 7, 0, 9, 10, 11, 12, 13, 14, 21, 24, 38)
A2M18_NAMES: tuple[str, ...] = ("MidHip", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
                                "Nose", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "LHeel", "RHeel",
                                "headtop")
JOINT_SETS = {"a2m18": A2M18_FROM_SPIN49, "spin49": tuple(range(49))}

# Class names, zero-based, as listed in sources.md §3.2 [S] (a third-party utilities file; not matched
# against ACTOR's action_classes.txt). The reader uses the file's own lines; writers default to these.
CLASS_NAMES: tuple[str, ...] = (
    "punching-and-knee-lifting", "marking-time-and-knee-lifting", "jumping-jack", "squatting", "forward-lunging",
    "left-lunging", "left-stretching", "raising-hand-and-jumping", "left-kicking", "rotation-clapping",
    "front-raising", "pulling-chest-expanders", "punching", "wrist-circling", "single-dumbbell-raising",
    "shoulder-raising", "elbow-circling", "dumbbell-one-arm-shoulder-pressing", "arm-circling",
    "dumbbell-shrugging", "pinching-back", "head-anticlockwise-circling", "shoulder-abduction",
    "deltoid-muscle-stretching", "straight-forward-flexion", "spinal-stretching", "dumbbell-side-bend",
    "standing-opposite-elbow-to-knee-crunch", "standing-rotation", "overhead-stretching", "upper-back-stretching",
    "knee-to-chest", "knee-circling", "alternate-knee-lifting", "bent-over-twist", "rope-skipping",
    "standing-toe-touches", "standing-gastrocnemius-calf", "single-leg-lateral-hopping", "high-knees-running")

REQUIRED_KEYS = ("pose", "joints3d", "orig_cam")
_NAME = re.compile(r"a(\d+)_d(\d+)_p(\d+)_c(\d+)_color\.avi")
_NAME_HELP = "expected a{action}_d{view}_p{subject:03d}_c{side}_color.avi, e.g. a13_d3_p102_c1_color.avi"


class UESTCError(ReaderError):
    """The UESTC (ACTOR) source is malformed; the message names the file and the reason."""


class UESTCNameError(UESTCError):
    """A UESTC video name does not follow ``a{a}_d{d}_p{ppp}_c{c}_color.avi`` or its ranges."""


class DroppedClipError(LookupError):
    """``read(i)`` asked for a video the reader drops (side-2 view 8, or no frames)."""


# -- names and splits -------------------------------------------------------------------------------
def parse_name(name: str, where: str | None = None) -> dict[str, int]:
    """``a13_d3_p102_c1_color.avi`` -> {action: 13, view: 3, subject: 102, side: 1}.

    Action is zero-based (0-39); view 1-8, subject 1-118, side 1-2. A leading folder is ignored.
    ``where`` (e.g. ``"info/names.txt line 7"``) prefixes the error message."""
    base = os.path.basename(name.strip())
    prefix = where or repr(name)
    m = _NAME.fullmatch(base)
    if m is None:
        raise UESTCNameError(f"{prefix}: malformed UESTC video name {name!r} ({_NAME_HELP})")
    action, view, subject, side = (int(g) for g in m.groups())
    for what, value, allowed in (("action a", action, range(NUM_ACTIONS)), ("view d", view, VIEWS),
                                 ("subject p", subject, SUBJECTS), ("side c", side, SIDES)):
        if value not in allowed:
            raise UESTCNameError(f"{prefix}: {what} is {value} in {name!r}, expected "
                                 f"{allowed.start}-{allowed.stop - 1}")
    return {"action": action, "view": view, "subject": subject, "side": side}


def clip_id_of(name: str) -> str:
    base = os.path.basename(name.strip())
    return base[: -len("_color.avi")] if base.endswith("_color.avi") else os.path.splitext(base)[0]


def split_of(subject: int) -> str:
    """ACTOR's cross-subject split: ``"train"`` for the 51 training subjects, ``"test"`` for the 67 others."""
    if subject not in SUBJECTS:
        raise ValueError(f"UESTC subject {subject} out of range 1-118")
    return "train" if subject in TRAIN_SUBJECTS else "test"


def is_dropped(view: int, side: int) -> bool:
    """Side-2 view 8 (moving camera) is not used by ACTOR."""
    return (view, side) == DROPPED_VIEW_SIDE


# -- geometry ---------------------------------------------------------------------------------------
def frontal_rotation(view: int, side: int) -> np.ndarray:
    """3x3 rotation taking a side-2 view to the frontal view: about +y by -view*pi/4 (identity on side 1)."""
    if side == 1:
        return np.eye(3)
    if is_dropped(view, side):
        raise ValueError("side-2 view 8 is a moving camera; it has no fixed frontal rotation")
    return axis_angle_to_matrix(np.array([0.0, -view * math.pi / 4.0, 0.0]))


def translation_from_orig_cam(orig_cam: np.ndarray, img_size: float = IMG_SIZE,
                              focal_length: float = FOCAL_LENGTH) -> np.ndarray:
    """(T, 4) VIBE ``orig_cam`` [sx, sy, tx, ty] -> (T, 3) float64 translation relative to frame 0.

    x = tx, y = ty, z = f / (0.5 * img_size * |sx|): the depth at which a perspective camera of focal
    length f sees the body at the weak-perspective scale (ACTOR computes it as f * h3d / h2d from the
    joints' bounding boxes, which is the same number; sy is unused, as in ACTOR). A zero scale gives a
    non-finite z; those frames end up invalid."""
    cam = np.asarray(orig_cam, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = focal_length / (0.5 * img_size * np.abs(cam[:, 0]))
    trans = np.stack([cam[:, 2], cam[:, 3], z], axis=-1)
    return trans - trans[:1]


# -- files ------------------------------------------------------------------------------------------
def _read_lines(root: str, rel: str) -> list[str]:
    path = os.path.join(root, rel)
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except FileNotFoundError:
        raise UESTCError(f"{path}: missing (expected the ACTOR UESTC layout: {PICKLE}, {NAMES}, {NUM_FRAMES}, "
                         f"{CLASSES})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UESTCError(f"{path}: cannot read: {exc}") from None
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


class UESTCReader:
    """The ACTOR UESTC folder. Loads and checks the index files and the pickle on open.

    ``len`` counts every video in names.txt; ``info[i]`` holds its parsed name; ``kept`` lists the
    indices that yield records and ``dropped`` the others as {index, name, reason}. ``read(i)``
    returns the record of a kept video (``DroppedClipError`` for a dropped one), iteration yields
    the kept records in names.txt order, ``report()`` summarises."""

    def __init__(self, root: str | os.PathLike, joint_set: str = "a2m18", fps: float = FPS,
                 digest: str | None = None):
        self.root = os.fspath(root)
        if not os.path.isdir(self.root):
            raise UESTCError(f"{self.root}: not a folder (expected the ACTOR UESTC layout)")
        if joint_set not in JOINT_SETS:
            raise ValueError(f"joint_set must be one of {', '.join(JOINT_SETS)}, got {joint_set!r}")
        self.joint_set = joint_set
        self.joint_index = np.array(JOINT_SETS[joint_set])
        self.fps = float(fps)
        self.names = _read_lines(self.root, NAMES)
        self.info = [parse_name(n, f"{os.path.join(self.root, NAMES)} line {i + 1}") for i, n in enumerate(self.names)]
        self.num_frames = self._read_counts()
        self.class_names = _read_lines(self.root, CLASSES)
        if len(self.class_names) != NUM_ACTIONS:
            raise UESTCError(f"{os.path.join(self.root, CLASSES)}: expected {NUM_ACTIONS} class names, got "
                             f"{len(self.class_names)}")
        if len(self.num_frames) != len(self.names):
            raise UESTCError(f"{os.path.join(self.root, NUM_FRAMES)}: has {len(self.num_frames)} counts but "
                             f"{NAMES} has {len(self.names)} names")
        self.pickle_path = os.path.join(self.root, PICKLE)
        if not os.path.isfile(self.pickle_path):
            raise UESTCError(f"{self.pickle_path}: missing (expected the ACTOR UESTC layout)")
        data = load_pickle(self.pickle_path)
        self._data = self._check_pickle(data)
        self.digest = digest or file_sha256(self.pickle_path)
        self.dropped: list[dict[str, Any]] = []
        self.kept: list[int] = []
        for i, meta in enumerate(self.info):
            reason = self._drop_reason(i)
            if reason:
                self.dropped.append({"index": i, "name": self.names[i], "reason": reason})
            else:
                self.kept.append(i)
        self._dropped_at = {d["index"]: d["reason"] for d in self.dropped}

    def _read_counts(self) -> list[int]:
        path = os.path.join(self.root, NUM_FRAMES)
        counts = []
        for i, line in enumerate(_read_lines(self.root, NUM_FRAMES)):
            try:
                value = int(line.strip())
            except ValueError:
                raise UESTCError(f"{path} line {i + 1}: expected an integer frame count, got {line!r}") from None
            if value < 0:
                raise UESTCError(f"{path} line {i + 1}: negative frame count {value}")
            counts.append(value)
        return counts

    def _check_pickle(self, data: Any) -> dict[str, list[Any]]:
        path = self.pickle_path
        if not isinstance(data, dict):
            raise UESTCError(f"{path}: expected a pickled dict of lists, got {type(data).__name__}")
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise UESTCError(f"{path}: missing key(s) {', '.join(missing)} (has: {', '.join(sorted(map(str, data)))})")
        for key, value in data.items():
            if not isinstance(value, (list, tuple)):
                raise UESTCError(f"{path}: key {key!r} must be a list (one entry per video), got "
                                 f"{type(value).__name__}")
            if len(value) != len(self.names):
                raise UESTCError(f"{path}: key {key!r} has {len(value)} entries but {NAMES} has "
                                 f"{len(self.names)} names")
        return data

    def _entry(self, index: int, key: str, shape_tail: tuple[int, ...]) -> np.ndarray:
        arr = self._data[key][index]
        where = f"{self.pickle_path}: {key!r} entry {index} ({self.names[index]})"
        tail = ", ".join(map(str, shape_tail))
        if not isinstance(arr, np.ndarray):
            raise UESTCError(f"{where}: expected a (T, {tail}) array, got {type(arr).__name__}")
        if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
            raise UESTCError(f"{where}: expected shape (T, {tail}), got {arr.shape}")
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise UESTCError(f"{where}: expected a numeric array, got dtype {arr.dtype}")
        return arr

    def _drop_reason(self, index: int) -> str | None:
        meta = self.info[index]
        if is_dropped(meta["view"], meta["side"]):
            return "side 2 view 8 (moving camera) is dropped, as in ACTOR"
        try:
            empty = self.length(index) == 0
        except UESTCError:
            return None  # a malformed entry is not dropped: reading it raises, naming the file and entry
        return "no frames (num_frames_min or VIBE length is 0)" if empty else None

    # -- access ------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.names)

    def length(self, index: int) -> int:
        """min(num_frames_min, VIBE frames), ACTOR's clip length."""
        return min(self.num_frames[index], int(self._entry(index, "joints3d", (49, 3)).shape[0]))

    def split(self, index: int) -> str:
        return split_of(self.info[index]["subject"])

    def _motion(self, index: int) -> tuple[np.ndarray, np.ndarray, int, int]:
        if index in self._dropped_at:
            raise DroppedClipError(f"{self.names[index]} (entry {index}): {self._dropped_at[index]}")
        joints49 = self._entry(index, "joints3d", (49, 3))
        cam = self._entry(index, "orig_cam", (4,))
        vibe_frames = int(joints49.shape[0])
        if cam.shape[0] != vibe_frames:
            raise UESTCError(f"{self.pickle_path}: entry {index} ({self.names[index]}): 'orig_cam' has "
                             f"{cam.shape[0]} frames but 'joints3d' has {vibe_frames}")
        n = self.length(index)
        meta = self.info[index]
        rot = frontal_rotation(meta["view"], meta["side"])
        trans = translation_from_orig_cam(cam[:n]) @ rot.T
        joints = joints49[:n].astype(np.float64) @ rot.T + trans[:, None, :]
        return joints, trans, n, vibe_frames

    def read(self, index: int) -> ClipRecord:
        """The ``ClipRecord`` of video ``index`` (names.txt order)."""
        if not 0 <= index < len(self):
            raise IndexError(f"{self.root}: video {index} out of range (0..{len(self) - 1})")
        joints, trans, n, vibe_frames = self._motion(index)
        meta = self.info[index]
        name = self.names[index]
        joints32 = joints[:, self.joint_index].astype(np.float32)[None]
        root = trans.astype(np.float32)[None]
        valid = np.isfinite(joints32).all(axis=(-2, -1)) & np.isfinite(root).all(axis=-1)
        frame_range = [0, n]
        frame_ids = self._data.get("frame_ids", [None] * len(self))[index]
        if isinstance(frame_ids, np.ndarray) and frame_ids.ndim == 1 and frame_ids.shape[0] >= n > 0:
            frame_range = [int(frame_ids[0]), int(frame_ids[n - 1]) + 1]
        notes = ["root: translation from orig_cam (relative to frame 0), added to the joints",
                 f"length min(num_frames_min={self.num_frames[index]}, VIBE frames={vibe_frames})",
                 "axes: VIBE camera frame (unverified, sources.md §8); fps not stated by the source"]
        if meta["side"] == 2:
            notes.append(f"side 2: rotated about +y by {-45 * meta['view']} degrees to the frontal view")
        class_id = meta["action"]
        record = ClipRecord(
            clip_id=clip_id_of(name), source=SOURCE, fps=self.fps, skeleton=self.joint_set, joints=joints32,
            valid=valid, frame=FRAME, root=root,
            source_meta={**meta, "camera": meta["side"], "split": split_of(meta["subject"]), "index": index,
                         "video": name, "num_frames_min": self.num_frames[index], "vibe_frames": vibe_frames,
                         "frontal_rotation_deg": 0 if meta["side"] == 1 else -45 * meta["view"]},
            labels=[{"space": LABEL_SPACE, "id": class_id, "name": self.class_names[class_id]}],
            provenance={"path": PICKLE, "digest": self.digest, "frame_range": frame_range, "entry": index,
                        "notes": notes},
            rotations=self.smpl_rotations(index)[None], rotation_skeleton="smpl24")
        return record.validate()

    __getitem__ = read

    def smpl_rotations(self, index: int) -> np.ndarray:
        """(T, 24, 3, 3) float32 SMPL rotations of video ``index`` (same length as its record), the
        global orientation (joint 0) rotated to the frontal view for side-2 videos."""
        if index in self._dropped_at:
            raise DroppedClipError(f"{self.names[index]} (entry {index}): {self._dropped_at[index]}")
        pose = self._entry(index, "pose", (72,))
        n = self.length(index)
        if pose.shape[0] < n:
            raise UESTCError(f"{self.pickle_path}: 'pose' entry {index} ({self.names[index]}) has "
                             f"{pose.shape[0]} frames, fewer than the clip's {n}")
        mats = axis_angle_to_matrix(pose[:n].astype(np.float64).reshape(n, 24, 3))
        meta = self.info[index]
        mats[:, 0] = frontal_rotation(meta["view"], meta["side"]) @ mats[:, 0]
        return mats.astype(np.float32)

    def __iter__(self) -> Iterator[ClipRecord]:
        for i in self.kept:
            yield self.read(i)

    def report(self) -> dict[str, Any]:
        """Counts of videos, kept, dropped (with reasons) and per split among the kept."""
        reasons: dict[str, int] = {}
        for d in self.dropped:
            reasons[d["reason"]] = reasons.get(d["reason"], 0) + 1
        splits = {"train": 0, "test": 0}
        for i in self.kept:
            splits[self.split(i)] += 1
        return {"videos": len(self), "kept": len(self.kept), "dropped": len(self.dropped),
                "dropped_reasons": reasons, "kept_per_split": splits,
                # ACTOR's names.txt is assumed to be in the real list's lexicographic order [I]
                "names_sorted": self.names == sorted(self.names)}
