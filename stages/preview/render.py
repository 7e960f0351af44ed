"""Skeleton frames: numpy projection of every frame at once, then OpenCV drawing per frame.

Bones come from the skeleton's parent list. Each actor has its own colour (a fixed palette), its
left side lighter and its right side darker; finger joints (SMPL-H/X, DSAG, Kinect hand tips) are
drawn with thinner lines and no dots. Bones are painted far to near (a stable sort on depth), so
the nearer limb wins. The floor grid lies on the ground plane, drawn once (the camera is fixed),
with the frame counter ``t/T`` and the label in Hershey text. Everything is integer pixel work on
fixed inputs (anti-aliased lines with sub-pixel ``shift``), so one OpenCV build gives the same
pixels every time.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from stages.preview.camera import NEAR, Camera

# RGB, one per actor (cycled past four).
PALETTE = ((255, 140, 40), (60, 160, 255), (90, 210, 110), (230, 90, 200))
BACKGROUND = (28, 30, 36)
GRID = (70, 74, 86)
TEXT = (235, 235, 235)
GRID_STEPS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0)  # metres between floor lines
_FINGERS = ("index", "middle", "pinky", "ring", "thumb", "handtip")
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_ONE = 1 << _SHIFT


@dataclass(frozen=True)
class Rendered:
    """``frames`` (T, H, W, 3) uint8 RGB; ``depth`` (T, H, W) float32 distance along the view
    (inf where no bone was drawn), or None when not asked for."""

    frames: np.ndarray
    depth: np.ndarray | None = None


def hand_mask(names) -> np.ndarray:
    """(J,) bool: the finger joints of a layout, by name (index/middle/pinky/ring/thumb/hand tip)."""
    return np.array([any(f in n.lower().replace("_", "") for f in _FINGERS) for n in names], bool)


def joint_sides(names) -> np.ndarray:
    """(J,) int8: +1 left, -1 right, 0 centre, from the joint names (``schemas.skeletons``)."""
    from schemas.skeletons import joint_side

    return np.array([{"left": 1, "right": -1}.get(joint_side(n) or "", 0) for n in names], np.int8)


def frames_digest(frames: np.ndarray) -> str:
    """sha256 of a frame stack (shape, dtype and pixels): what the determinism checks compare."""
    h = hashlib.sha256(f"{frames.shape}|{frames.dtype}".encode())
    h.update(np.ascontiguousarray(frames).tobytes())
    return h.hexdigest()


def _bone_colour(actor: int, side: int) -> tuple[int, int, int]:
    base = np.asarray(PALETTE[actor % len(PALETTE)], np.float64)
    if side > 0:
        base = base + (255.0 - base) * 0.45
    elif side < 0:
        base = base * 0.7
    return tuple(int(v) for v in np.rint(base))


def _grid_lines(camera: Camera, floor_y: float, step: float | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Floor lines (world endpoints) over a square around the camera target; ``step`` apart, or
    (None) the first of 0.25, 0.5, 1, 2, 5, 10 m giving at most 16 lines a side."""
    tx, tz = camera.target[0], camera.target[2]
    reach = float(np.linalg.norm(np.subtract(camera.eye, camera.target))) * 0.9
    if step is None:
        step = next((s for s in GRID_STEPS if 2 * reach / s <= 16), GRID_STEPS[-1])
    lo_x, hi_x = np.floor((tx - reach) / step) * step, np.ceil((tx + reach) / step) * step
    lo_z, hi_z = np.floor((tz - reach) / step) * step, np.ceil((tz + reach) / step) * step
    lines = []
    for x in np.arange(lo_x, hi_x + step / 2, step):
        lines.append((np.array([x, floor_y, lo_z]), np.array([x, floor_y, hi_z])))
    for z in np.arange(lo_z, hi_z + step / 2, step):
        lines.append((np.array([lo_x, floor_y, z]), np.array([hi_x, floor_y, z])))
    return lines


def _clip_near(a: np.ndarray, b: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray] | None:
    """A world segment cut to the part in front of the near plane (None if none is)."""
    fwd = camera.basis()[2]
    da, db = float((a - camera.eye) @ fwd), float((b - camera.eye) @ fwd)
    near = NEAR * 2
    if da < near and db < near:
        return None
    if da < near:
        a = a + (b - a) * (near - da) / (db - da)
    elif db < near:
        b = b + (a - b) * (near - db) / (da - db)
    return a, b


def _pt(uv: np.ndarray) -> tuple[int, int]:
    return int(np.rint(uv[0] * _ONE)), int(np.rint(uv[1] * _ONE))


def background(camera: Camera, floor_y: float | None, grid_step: float | None = None,
               line_type: int | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the backdrop and floor grid every frame starts from."""
    import cv2

    line_type = cv2.LINE_AA if line_type is None else line_type
    img = np.empty((camera.height, camera.width, 3), np.uint8)
    img[:] = BACKGROUND
    if floor_y is None:
        return img
    limit = 4 * max(camera.width, camera.height)
    for a, b in _grid_lines(camera, float(floor_y), grid_step):
        cut = _clip_near(a, b, camera)
        if cut is None:
            continue
        uv, _ = camera.project(np.stack(cut))
        if not np.isfinite(uv).all() or np.abs(uv).max() > limit:
            continue  # a line reaching past the frame far enough to overflow cv2's fixed point
        cv2.line(img, _pt(uv[0]), _pt(uv[1]), GRID, 1, line_type, _SHIFT)
    return img


def render_frames(joints: np.ndarray, parents, camera: Camera, *, valid: np.ndarray | None = None,
                  label: str = "", hands: np.ndarray | None = None, sides: np.ndarray | None = None,
                  floor_y: float | None = None, frame_numbers=None, total_frames: int | None = None,
                  with_depth: bool = False, antialias: bool = True) -> Rendered:
    """Draw ``joints`` (T, P, J, 3) or (T, J, 3), canonical frame, metres, with bones ``parents``
    (J,) (-1 = root) seen by ``camera``. ``valid`` (T, P) hides absent actors; ``hands`` (J,) bool
    marks finger joints (thin lines); ``sides`` (J,) +1/-1/0 tint left/right. The counter shows
    ``frame_numbers[t] + 1`` / ``total_frames`` (default: t + 1 / T). ``antialias`` False draws
    hard-edged lines: a dozen colours, which GIF compresses several times better."""
    import cv2

    joints = np.asarray(joints)
    if joints.ndim == 3:
        joints = joints[:, None]
    if joints.ndim != 4 or joints.shape[-1] != 3:
        raise ValueError(f"render_frames: joints must be (T, P, J, 3) or (T, J, 3), got {joints.shape}")
    t_count, actors, n_joints = joints.shape[:3]
    parents = np.asarray(parents, np.int64)
    if parents.shape != (n_joints,):
        raise ValueError(f"render_frames: {len(parents)} parents for {n_joints} joints")
    hands = np.zeros(n_joints, bool) if hands is None else np.asarray(hands, bool)
    sides = np.zeros(n_joints, np.int8) if sides is None else np.asarray(sides)
    valid = np.ones((t_count, actors), bool) if valid is None else np.asarray(valid, bool)
    numbers = np.arange(t_count) if frame_numbers is None else np.asarray(frame_numbers)
    total = t_count if total_frames is None else int(total_frames)

    uv, depth = camera.project(joints)  # (T, P, J, 2), (T, P, J): one vectorised projection
    ok = np.isfinite(uv).all(axis=-1) & (depth > NEAR) & valid[:, :, None]
    child = np.arange(n_joints)  # every joint ends one "bone"; a root's bone is a dot on itself
    par = np.where(parents >= 0, parents, child)
    bone_depth = (depth[:, :, child] + depth[:, :, par]) / 2.0  # (T, P, B)
    bone_ok = ok[:, :, child] & ok[:, :, par]
    scale = camera.height / 240.0
    thick, thin = max(1, int(round(2 * scale))), 1
    dot = max(1, int(round(2.5 * scale)))
    colours = [[_bone_colour(p, int(sides[j])) for j in child] for p in range(actors)]
    font, font_scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4 * scale
    text_thick = max(1, int(round(scale)))
    line_type = cv2.LINE_AA if antialias else cv2.LINE_8
    base = background(camera, floor_y, line_type=line_type)
    frames = np.empty((t_count, camera.height, camera.width, 3), np.uint8)
    depths = np.full((t_count, camera.height, camera.width), np.inf, np.float32) if with_depth else None
    fixed = np.rint(uv * _ONE)
    fixed = np.where(np.isfinite(fixed), fixed, 0).astype(np.int64)
    for t in range(t_count):
        img = frames[t]
        img[:] = base
        flat_depth = bone_depth[t].reshape(-1)
        order = np.argsort(-flat_depth, kind="stable")  # far to near
        for k in order:
            p, b = divmod(int(k), len(child))
            if not bone_ok[t, p, b]:
                continue
            j, q = int(child[b]), int(par[b])
            a_pt = (int(fixed[t, p, q, 0]), int(fixed[t, p, q, 1]))
            b_pt = (int(fixed[t, p, j, 0]), int(fixed[t, p, j, 1]))
            is_hand = bool(hands[j])
            width = thin if is_hand else thick
            cv2.line(img, a_pt, b_pt, colours[p][b], width, line_type, _SHIFT)
            if not is_hand:
                cv2.circle(img, b_pt, dot * _ONE, colours[p][b], -1, line_type, _SHIFT)
            if depths is not None:
                cv2.line(depths[t], a_pt, b_pt, float(flat_depth[k]), width + 1, cv2.LINE_8, _SHIFT)
        cv2.putText(img, f"{int(numbers[t]) + 1}/{total}", (int(6 * scale), int(16 * scale)), font, font_scale,
                    TEXT, text_thick, line_type)
        if label:
            cv2.putText(img, label, (int(6 * scale), camera.height - int(8 * scale)), font, font_scale, TEXT,
                        text_thick, line_type)
    return Rendered(frames, depths)
