"""Writer of UESTC's ACTOR layout from given arrays (the motion itself comes from elsewhere).

Writes, under ``root`` (sources.md §3.1)::

    vibe_cache_refined.pkl     {"pred_cam", "orig_cam", "pose", "betas", "joints3d", "bboxes",
                                "frame_ids"}: a plain dict of lists, one entry per video in names.txt
                                order (the key order of ACTOR's uestc_vibe_postprocessing.py)
    info/names.txt             a{action}_d{view}_p{subject:03d}_c{side}_color.avi, one per line
    info/num_frames_min.txt    one int per line
    info/action_classes.txt    40 class names, one per line

Arrays are written as float32 (VIBE's output dtype [I]) and ``frame_ids`` as int64. Videos are
written in the order given: pass them in ACTOR's lexicographic name order (``sorted_by_name``) to
mirror the real files. ``pred_cam``, ``betas``, ``bboxes`` and ``frame_ids`` default to zeros /
``arange(T)`` when not given; ACTOR's loader does not read them.
"""

from __future__ import annotations

import os
import pickle
from typing import Any, Mapping, Sequence

import numpy as np

from stages.readers.uestc import (
    CLASS_NAMES,
    CLASSES,
    NAMES,
    NUM_ACTIONS,
    NUM_FRAMES,
    PICKLE,
    parse_name,
)

PICKLE_KEYS = ("pred_cam", "orig_cam", "pose", "betas", "joints3d", "bboxes", "frame_ids")
_TAILS = {"pred_cam": (3,), "orig_cam": (4,), "pose": (72,), "betas": (10,), "joints3d": (49, 3), "bboxes": (4,)}


def video_name(action: int, view: int, subject: int, side: int) -> str:
    """(13, 3, 102, 1) -> a13_d3_p102_c1_color.avi (checked with the reader's parser)."""
    name = f"a{int(action)}_d{int(view)}_p{int(subject):03d}_c{int(side)}_color.avi"
    parse_name(name)
    return name


def sorted_by_name(videos: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """``videos`` in the lexicographic order of their names (the order of the real name lists)."""
    return sorted(videos, key=_name_of)


def _name_of(video: Mapping[str, Any]) -> str:
    if "name" in video:
        parse_name(video["name"])
        return str(video["name"])
    return video_name(video["action"], video["view"], video["subject"], video["side"])


def write_uestc_actor(root: str | os.PathLike, videos: Sequence[Mapping[str, Any]],
                      class_names: Sequence[str] = CLASS_NAMES, protocol: int = 4) -> list[str]:
    """Write the ACTOR UESTC folder. Each video is a mapping with ``name`` (or ``action``, ``view``,
    ``subject``, ``side``), ``pose`` (T, 72), ``joints3d`` (T, 49, 3), ``orig_cam`` (T, 4), optional
    ``num_frames`` (the info/num_frames_min.txt count, default T) and optional ``pred_cam`` (T, 3),
    ``betas`` (T, 10), ``bboxes`` (T, 4), ``frame_ids`` (T,). Returns the names in file order."""
    if len(class_names) != NUM_ACTIONS:
        raise ValueError(f"expected {NUM_ACTIONS} class names, got {len(class_names)}")
    names: list[str] = []
    counts: list[int] = []
    data: dict[str, list[np.ndarray]] = {key: [] for key in PICKLE_KEYS}
    for i, video in enumerate(videos):
        name = _name_of(video)
        joints = np.asarray(video["joints3d"])
        frames = int(joints.shape[0]) if joints.ndim else 0
        arrays = {"pose": video["pose"], "joints3d": joints, "orig_cam": video["orig_cam"],
                  "pred_cam": video.get("pred_cam", np.zeros((frames, 3))),
                  "betas": video.get("betas", np.zeros((frames, 10))),
                  "bboxes": video.get("bboxes", np.zeros((frames, 4)))}
        for key, arr in arrays.items():
            arr = np.asarray(arr, dtype=np.float32)
            if key == "pose" and arr.ndim == 3 and arr.shape[1:] == (24, 3):
                arr = arr.reshape(arr.shape[0], 72)
            if arr.shape != (frames, *_TAILS[key]):
                raise ValueError(f"video {i} ({name}): {key} must have shape {(frames, *_TAILS[key])}, got {arr.shape}")
            data[key].append(arr)
        frame_ids = np.asarray(video.get("frame_ids", np.arange(frames)), dtype=np.int64)
        if frame_ids.shape != (frames,):
            raise ValueError(f"video {i} ({name}): frame_ids must have shape ({frames},), got {frame_ids.shape}")
        data["frame_ids"].append(frame_ids)
        num_frames = int(video.get("num_frames", frames))
        if num_frames < 0:
            raise ValueError(f"video {i} ({name}): num_frames must be >= 0, got {num_frames}")
        names.append(name)
        counts.append(num_frames)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"duplicate video name(s): {', '.join(dup[:5])}")
    root = os.fspath(root)
    os.makedirs(os.path.join(root, "info"), exist_ok=True)
    for rel, lines in ((NAMES, names), (NUM_FRAMES, [str(c) for c in counts]), (CLASSES, list(class_names))):
        with open(os.path.join(root, rel), "w", encoding="utf-8", newline="\n") as f:
            f.write("".join(f"{line}\n" for line in lines))
    with open(os.path.join(root, PICKLE), "wb") as f:
        pickle.dump(data, f, protocol=protocol)
    return names
