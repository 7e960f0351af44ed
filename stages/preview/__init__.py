"""Skeleton previews of canonical clip records: a fixed camera (``camera``), OpenCV drawing
(``render``) and MP4 / GIF / WebP / PNG / EXR files (``writers``); ``motionpipe preview`` is
``cli``, the ``preview`` stages are ``stages.steps.previews`` (docs/previews.md).

This module turns a record (or a bare joints array) into a :class:`ClipView` (joints in the
canonical y-up frame, bones, finger and side masks, a display label) and renders it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from stages.preview.camera import fit_camera, to_canonical
from stages.preview.render import Rendered, frames_digest, hand_mask, joint_sides, render_frames

__all__ = ["ClipView", "clip_view", "view_from_joints", "select_frames", "render_view", "frames_digest",
           "Rendered", "GUESS_SKELETON"]

# Joint count -> skeleton of a bare ``.npy`` joints file (``--skeleton`` overrides).
GUESS_SKELETON = {17: "h36m17", 18: "a2m18", 22: "t2m22", 24: "smpl24", 25: "ntu25", 32: "h36m32",
                  49: "spin49", 52: "smplh52", 55: "smplx55"}
_FEET = ("foot", "ankle", "toe", "heel")


@dataclass(frozen=True)
class ClipView:
    """What the renderer needs from one clip. ``joints`` (T, P, J, 3) float64 in the canonical
    frame; ``valid`` (T, P); ``parents`` (J,) with -1 for roots (all -1 for keypoint sets)."""

    clip_id: str
    joints: np.ndarray
    valid: np.ndarray
    parents: np.ndarray
    names: tuple[str, ...]
    fps: float
    frame: str = "canonical"
    skeleton: str = ""
    source: str = ""
    label: str = ""

    @property
    def frames(self) -> int:
        return int(self.joints.shape[0])

    def floor_y(self) -> float | None:
        """Height of the ground plane: the lowest foot joint (any joint if none is named so)."""
        feet = [j for j, n in enumerate(self.names) if any(f in n.lower() for f in _FEET)]
        pts = self.joints[:, :, feet or slice(None), 1][self.valid]
        pts = pts[np.isfinite(pts)]
        return float(pts.min()) if pts.size else None


def display_label(labels: list[dict[str, Any]], space: str = "") -> tuple[dict[str, Any] | None, str]:
    """The label in ``space`` (default: the first) and its display text, e.g. ``walk (1)``."""
    chosen = [lab for lab in labels if not space or lab.get("space") == space]
    if not chosen:
        return None, ""
    lab = chosen[0]
    return lab, f"{lab.get('name')} ({lab.get('id')})"


def _skeleton_layout(skeleton: str, n_joints: int) -> tuple[np.ndarray, tuple[str, ...]]:
    from schemas.skeletons import get_skeleton

    try:
        skel = get_skeleton(skeleton)
    except KeyError:
        skel = None
    if skel is None or skel.num_joints != n_joints:
        return np.full(n_joints, -1, np.int64), tuple(f"joint{j}" for j in range(n_joints))
    parents = np.full(n_joints, -1, np.int64) if skel.parents is None else np.asarray(skel.parents, np.int64)
    return parents, skel.names


def clip_view(record: dict[str, Any], label_space: str = "") -> ClipView:
    """A canonical clip record (``ClipRecord.to_record()`` or a stored output) as a ClipView."""
    meta = record["meta"]
    joints = np.asarray(record["joints"])  # (P, T, J, 3)
    canon = to_canonical(joints, meta.get("frame", {}).get("to_canonical", np.eye(4)))
    valid = np.asarray(record["valid"], bool) & np.isfinite(canon).all(axis=(-1, -2))
    parents, names = _skeleton_layout(meta.get("skeleton", ""), joints.shape[2])
    _, label = display_label(meta.get("labels") or [], label_space)
    return ClipView(clip_id=str(meta.get("clip_id", "")), joints=canon.transpose(1, 0, 2, 3), valid=valid.T,
                    parents=parents, names=names, fps=float(meta.get("fps") or 20.0),
                    frame=str(meta.get("frame", {}).get("tag", "canonical")), skeleton=str(meta.get("skeleton", "")),
                    source=str(meta.get("source", "")), label=label)


def view_from_joints(joints: np.ndarray, *, clip_id: str = "", skeleton: str | None = None, fps: float = 20.0,
                     frame: str = "canonical", label: str = "") -> ClipView:
    """A bare joints array (T, J, 3), or (P, T, J, 3) as in clip records, in frame ``frame``
    (``schemas.clip.FRAMES``); the skeleton is guessed from J unless given."""
    from schemas.clip import FRAMES

    arr = np.asarray(joints)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"{clip_id or 'joints'}: expected (T, J, 3) or (P, T, J, 3), got shape {np.shape(joints)}")
    if frame not in FRAMES:
        raise ValueError(f"unknown frame {frame!r} (known: {', '.join(FRAMES)})")
    skeleton = skeleton or GUESS_SKELETON.get(arr.shape[2], "")
    canon = to_canonical(arr, FRAMES[frame])
    parents, names = _skeleton_layout(skeleton, arr.shape[2])
    valid = np.isfinite(canon).all(axis=(-1, -2))
    return ClipView(clip_id=clip_id, joints=canon.transpose(1, 0, 2, 3), valid=valid.T, parents=parents,
                    names=names, fps=float(fps), frame=frame, skeleton=skeleton, label=label)


def select_frames(total: int, max_frames: int = 0, stride: int = 0) -> np.ndarray:
    """Frame indices: every ``stride``-th frame; with ``stride`` 0, the smallest stride that keeps
    at most ``max_frames`` (0: all frames)."""
    if stride <= 0:
        stride = 1 if max_frames <= 0 else max(1, -(-total // max_frames))
    idx = np.arange(0, total, stride)
    return idx[:max_frames] if max_frames > 0 else idx


def render_view(view: ClipView, width: int = 320, height: int = 240, *, indices=None, camera_kind: str = "pinhole",
                with_depth: bool = False, label: str | None = None, antialias: bool = True) -> Rendered:
    """Render the frames ``indices`` (default: all) of ``view``; the camera is fitted to every
    frame of the clip, so a subset shows the same framing as the whole."""
    idx = np.arange(view.frames) if indices is None else np.asarray(indices, np.int64)
    pts = view.joints[view.valid]
    camera = fit_camera(pts, width, height, frame_tag=view.frame, kind=camera_kind)
    return render_frames(view.joints[idx], view.parents, camera, valid=view.valid[idx],
                         label=view.label if label is None else label, hands=hand_mask(view.names),
                         sides=joint_sides(view.names), floor_y=view.floor_y(), frame_numbers=idx,
                         total_frames=view.frames, with_depth=with_depth, antialias=antialias)
