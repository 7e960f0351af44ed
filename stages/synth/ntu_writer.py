"""Writer of NTU RGB+D Kinect v2 ``.skeleton`` files in the exact native layout, with the quirks.

Layout (sources.md §1.2, checked against the real samples in shared/samples/ntu/): the frame count
on its own line; per frame the body count; per body the 10-token header line, the joint count line
``25`` and 25 joint lines of 12 tokens; single spaces between tokens, CRLF after every line (the
last one too). Numbers are written the way the samples show them, which is .NET's default
``float.ToString()``: 7 significant digits, trailing zeros dropped, no leading ``+``, scientific
notation with a signed two-digit exponent below 1e-4 (``-7.257856E-05``), ``0`` for zero,
``NaN`` for NaN. Integer fields (bodyID, states, counts) are plain integers. Floats are rounded to
float32 first, as the Kinect SDK stores them.

Quirks (sources.md §1.4) are options of ``write_skeleton_file`` / ``skeleton_bytes``: LF instead of
CRLF, frames with 0 bodies, a spurious (noise) second body, NaN or all-zero joint lines, and a
truncated file. ``synth_person`` and ``synth_clip`` make plausible moving Kinect-25 bodies.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

NUM_JOINTS = 25
LEAF_JOINTS = (3, 15, 19, 21, 22, 23, 24)  # orientation written as 0 0 0 0 (sources.md §1.2)

# A standing Kinect-25 body, metres relative to SpineBase (x, y, z): joint order of sources.md §6.4.
_TEMPLATE = np.array([
    (0.00, 0.00, 0.00), (0.00, 0.30, 0.01), (0.00, 0.56, 0.00), (0.00, 0.68, -0.01),      # spine, neck, head
    (-0.18, 0.49, 0.02), (-0.22, 0.23, 0.04), (-0.24, 0.00, 0.03), (-0.25, -0.07, 0.02),  # left arm
    (0.18, 0.49, 0.02), (0.22, 0.23, 0.04), (0.24, 0.00, 0.03), (0.25, -0.07, 0.02),      # right arm
    (-0.08, -0.03, 0.01), (-0.09, -0.45, 0.03), (-0.09, -0.85, 0.06), (-0.10, -0.90, -0.04),  # left leg
    (0.08, -0.03, 0.01), (0.09, -0.45, 0.03), (0.09, -0.85, 0.06), (0.10, -0.90, -0.04),      # right leg
    (0.00, 0.48, 0.01), (-0.26, -0.15, 0.02), (-0.22, -0.10, 0.00), (0.26, -0.15, 0.02),      # spine shoulder,
    (0.22, -0.10, 0.00),                                                                        # hand tips, thumbs
], dtype=np.float64)


@dataclass
class SynthBody:
    """One body record. Only ``body_id`` and ``xyz`` are required; depth/colour pixels default to a
    pinhole projection of ``xyz``, orientations to a fixed unit quaternion (0 0 0 0 for leaves),
    joint tracking states to 2 (tracked)."""

    body_id: int
    xyz: np.ndarray  # (25, 3) metres, Kinect camera space
    depth_xy: np.ndarray | None = None  # (25, 2) depth-image pixels
    color_xy: np.ndarray | None = None  # (25, 2) colour-image pixels
    orientation: np.ndarray | None = None  # (25, 4) w x y z
    joint_tracking_state: np.ndarray | None = None  # (25,) ints 0-2
    clipped_edges: int = 0
    hand_left_confidence: int = 1
    hand_left_state: int = 1
    hand_right_confidence: int = 1
    hand_right_state: int = 1
    is_restricted: int = 0
    lean: tuple[float, float] = (0.0, 0.0)
    tracking_state: int = 2
    nan_joints: tuple[int, ...] = field(default=())  # joints written as NaN lines
    zero_joints: tuple[int, ...] = field(default=())  # joints written as all-zero lines


def format_number(value: float | int) -> str:
    """A number as the real files write it (see the module docstring); ints stay exact."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    v = float(np.float32(value))
    if v != v:
        return "NaN"
    if v in (float("inf"), float("-inf")):
        return "Infinity" if v > 0 else "-Infinity"
    if v == 0.0:
        return "0"  # also for -0.0
    return f"{v:.7G}"


def project(xyz: np.ndarray, f: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole projection of (..., 3) camera-space points to (..., 2) pixels."""
    z = np.where(np.abs(xyz[..., 2]) > 1e-6, xyz[..., 2], 1.0)
    return np.stack([cx - f * xyz[..., 0] / z, cy - f * xyz[..., 1] / z], axis=-1)


def _body_lines(body: SynthBody) -> list[str]:
    xyz = np.asarray(body.xyz, dtype=np.float64).reshape(NUM_JOINTS, 3)
    depth = project(xyz, 365.0, 256.0, 212.0) if body.depth_xy is None else np.asarray(body.depth_xy, np.float64)
    color = project(xyz, 1060.0, 960.0, 540.0) if body.color_xy is None else np.asarray(body.color_xy, np.float64)
    if body.orientation is None:
        orient = np.tile([0.9238795, 0.0, 0.3826834, 0.0], (NUM_JOINTS, 1))
        orient[list(LEAF_JOINTS)] = 0.0
    else:
        orient = np.asarray(body.orientation, np.float64)
    state = (np.full(NUM_JOINTS, 2) if body.joint_tracking_state is None
             else np.asarray(body.joint_tracking_state)).astype(np.int64)
    header = [int(body.body_id), int(body.clipped_edges), int(body.hand_left_confidence), int(body.hand_left_state),
              int(body.hand_right_confidence), int(body.hand_right_state), int(body.is_restricted),
              float(body.lean[0]), float(body.lean[1]), int(body.tracking_state)]
    lines = [" ".join(format_number(v) for v in header), str(NUM_JOINTS)]
    for j in range(NUM_JOINTS):
        if j in body.zero_joints:
            lines.append(" ".join(["0"] * 12))
            continue
        floats = list(xyz[j]) + list(depth[j]) + list(color[j]) + list(orient[j])
        if j in body.nan_joints:
            floats = [float("nan")] * 11
        lines.append(" ".join([format_number(v) for v in floats] + [str(int(state[j]))]))
    return lines


def _as_body(body: SynthBody | Mapping) -> SynthBody:
    return body if isinstance(body, SynthBody) else SynthBody(**body)


def skeleton_bytes(bodies_per_frame: Sequence[Sequence[SynthBody | Mapping]], crlf: bool = True, *,
                   empty_frames: Iterable[int] = (), spurious_frames: Iterable[int] = (),
                   spurious_id: int = 72057594037900001, spurious_first: bool = False,
                   nan_rows: Iterable[tuple[int, int, int]] = (), zero_rows: Iterable[tuple[int, int, int]] = (),
                   truncate_at: int | None = None, seed: int = 0) -> bytes:
    """The bytes of a ``.skeleton`` file holding ``bodies_per_frame`` (one list of bodies per frame,
    in listing order; ``SynthBody`` or its fields as a mapping).

    Quirks: ``crlf=False`` writes LF line ends; frames in ``empty_frames`` list no body; frames in
    ``spurious_frames`` get an extra noise body (a flat, wide, table-like object, bodyID
    ``spurious_id``) listed last (first with ``spurious_first``); ``nan_rows`` / ``zero_rows`` are
    (frame, listed body, joint) triples written as a NaN line (11 NaN fields, tracking state 0) or
    an all-zero line; ``truncate_at`` keeps only that many leading bytes."""
    empty = set(empty_frames)
    spurious = set(spurious_frames)
    nan_at: dict[tuple[int, int], list[int]] = {}
    zero_at: dict[tuple[int, int], list[int]] = {}
    for rows, at in ((nan_rows, nan_at), (zero_rows, zero_at)):
        for f, b, j in rows:
            at.setdefault((int(f), int(b)), []).append(int(j))
    rng = np.random.default_rng(seed)
    lines = [str(len(bodies_per_frame))]
    for f, bodies in enumerate(bodies_per_frame):
        listed = [] if f in empty else [_as_body(b) for b in bodies]
        if f in spurious:
            noise = noise_body(spurious_id, rng)
            listed = [noise] + listed if spurious_first else listed + [noise]
        lines.append(str(len(listed)))
        for b, body in enumerate(listed):
            nan_j, zero_j = tuple(nan_at.get((f, b), ())), tuple(zero_at.get((f, b), ()))
            if nan_j or zero_j:
                body = SynthBody(**{**body.__dict__, "nan_joints": tuple(body.nan_joints) + nan_j,
                                    "zero_joints": tuple(body.zero_joints) + zero_j})
                if nan_j:
                    state = (np.full(NUM_JOINTS, 2) if body.joint_tracking_state is None
                             else np.array(body.joint_tracking_state))
                    state[list(nan_j)] = 0
                    body.joint_tracking_state = state
            lines.extend(_body_lines(body))
    eol = "\r\n" if crlf else "\n"
    data = (eol.join(lines) + eol).encode("ascii")
    return data if truncate_at is None else data[:truncate_at]


def write_skeleton_file(path: str | os.PathLike, bodies_per_frame: Sequence[Sequence[SynthBody | Mapping]],
                        crlf: bool = True, **quirks) -> bytes:
    """Write ``skeleton_bytes(bodies_per_frame, crlf, **quirks)`` to ``path``; returns the bytes."""
    data = skeleton_bytes(bodies_per_frame, crlf, **quirks)
    os.makedirs(os.path.dirname(os.fspath(path)) or ".", exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)
    return data


def noise_body(body_id: int, rng: np.random.Generator,
               centre: tuple[float, float, float] = (0.6, -0.4, 3.2)) -> SynthBody:
    """A table-like noise body: joints spread 1.2 m in x but only 0.1 m in y, a little jitter."""
    xyz = np.zeros((NUM_JOINTS, 3))
    xyz[:, 0] = np.linspace(-0.6, 0.6, NUM_JOINTS)
    xyz[:, 1] = 0.05 * np.sin(np.arange(NUM_JOINTS))
    xyz[:, 2] = 0.1 * np.cos(np.arange(NUM_JOINTS))
    xyz += np.asarray(centre) + rng.normal(scale=0.01, size=(NUM_JOINTS, 3))
    return SynthBody(body_id=body_id, xyz=np.round(xyz, 4), tracking_state=2,
                     joint_tracking_state=np.ones(NUM_JOINTS, np.int64))


def synth_person(frames: int, body_id: int, *, seed: int = 0, position: tuple[float, float, float] = (0.0, -0.1, 3.2),
                 amplitude: float = 0.3) -> list[SynthBody]:
    """``frames`` records of one standing person waving both arms (``amplitude`` metres) and
    swaying, at ``position`` (SpineBase, camera space). Coordinates are rounded to 0.1 mm so the
    written text converts back to the same float32 values."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    freq = rng.uniform(0.5, 1.0)
    phase = rng.uniform(0, 2 * np.pi)
    out = []
    for i in range(frames):
        xyz = _TEMPLATE.copy()
        wave = amplitude * np.sin(2 * np.pi * freq * t[i] + phase)
        xyz[[5, 6, 7, 21, 22], 1] += wave * np.array([0.5, 1.0, 1.1, 1.2, 1.1])
        xyz[[9, 10, 11, 23, 24], 1] -= wave * np.array([0.5, 1.0, 1.1, 1.2, 1.1])
        xyz[:, 0] += 0.05 * np.sin(2 * np.pi * 0.3 * t[i] + phase)
        xyz += np.asarray(position) + rng.normal(scale=0.002, size=xyz.shape)
        out.append(SynthBody(body_id=body_id, xyz=np.round(xyz, 4), lean=(round(0.01 * np.sin(t[i]), 4), 0.0)))
    return out


def synth_clip(frames: int, people: int = 1, *, seed: int = 0,
               first_id: int = 72057594037931600) -> list[list[SynthBody]]:
    """``bodies_per_frame`` for ``people`` (1 or 2) persons side by side, the first moving most."""
    persons = [synth_person(frames, first_id + 7 * k, seed=seed + k, position=(0.45 - 0.9 * k, -0.1, 3.2 + 0.2 * k),
                            amplitude=0.3 / (1 + 2 * k)) for k in range(people)]
    return [[p[i] for p in persons] for i in range(frames)]
