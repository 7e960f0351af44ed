"""Procedural motion on the SMPL-24 skeleton, different for each action class, so that models
trained on synthetic datasets have something to learn.

Motions are joint-angle curves (local axis-angle per joint and frame) applied to the default
rest skeleton by forward kinematics. SMPL's frame: y up, +z forward, +x to the body's left.
Every clip is drawn from ``numpy.random.default_rng(seed)``: the same seed gives the same bytes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# SMPL-24 joint indices used below (schemas/skeletons.py has the full table, sources.md §6.1).
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = range(12, 22)

SINGLE_ACTIONS = ("walk", "arm_raise", "jump", "throw", "wave", "sit")
TWO_PERSON_ACTIONS = ("approach_handshake",)
ACTIONS = SINGLE_ACTIONS + TWO_PERSON_ACTIONS
ARMS_DOWN = np.deg2rad(70.0)  # shoulder angle from the T-pose down to the sides


@dataclass
class Motion:
    """One generated clip: P persons, T frames, on SMPL-24."""

    action: str
    fps: float
    axis_angle: np.ndarray  # (P, T, 24, 3) float64 local rotations
    root: np.ndarray  # (P, T, 3) float64 root translation, metres
    joints: np.ndarray  # (P, T, 24, 3) float32, metres

    @property
    def frames(self) -> int:
        return int(self.joints.shape[1])


def _base_pose(T: int) -> np.ndarray:
    """Standing with arms at the sides: (T, 24, 3) axis-angle."""
    pose = np.zeros((T, 24, 3))
    pose[:, L_SHOULDER, 2] = -ARMS_DOWN
    pose[:, R_SHOULDER, 2] = ARMS_DOWN
    return pose


def _walk(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray, speed: float = 1.1) -> None:
    freq = rng.uniform(0.8, 1.1)
    phase = 2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi)
    amp = np.deg2rad(rng.uniform(20, 30))
    pose[:, L_HIP, 0] = -amp * np.sin(phase)
    pose[:, R_HIP, 0] = amp * np.sin(phase)
    pose[:, L_KNEE, 0] = amp * 1.6 * np.clip(np.sin(phase + np.pi / 2), 0, None)
    pose[:, R_KNEE, 0] = amp * 1.6 * np.clip(np.sin(phase - np.pi / 2), 0, None)
    pose[:, L_SHOULDER, 0] = 0.8 * amp * np.sin(phase)
    pose[:, R_SHOULDER, 0] = -0.8 * amp * np.sin(phase)
    root[:, 2] += speed * rng.uniform(0.85, 1.15) * t
    root[:, 1] += 0.02 * np.abs(np.sin(phase))


def _arm_raise(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray) -> None:
    lift = np.sin(np.pi * t / t[-1]) if t[-1] > 0 else np.zeros_like(t)
    top = np.deg2rad(rng.uniform(140, 160))
    pose[:, L_SHOULDER, 2] = -ARMS_DOWN + top * lift
    pose[:, R_SHOULDER, 2] = ARMS_DOWN - top * lift


def _jump(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray) -> None:
    u = t / t[-1] if t[-1] > 0 else np.zeros_like(t)
    crouch = np.exp(-((u - 0.3) / 0.1) ** 2) + np.exp(-((u - 0.8) / 0.08) ** 2)
    flight = np.clip(np.sin(np.pi * (u - 0.42) / 0.3), 0, None) * ((u > 0.42) & (u < 0.72))
    depth = np.deg2rad(rng.uniform(35, 50))
    for hip, knee, ankle in ((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE)):
        pose[:, hip, 0] = -depth * crouch
        pose[:, knee, 0] = 2 * depth * crouch
        pose[:, ankle, 0] = -depth * crouch
    root[:, 1] += rng.uniform(0.2, 0.35) * flight - 0.15 * crouch


def _throw(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray) -> None:
    u = t / t[-1] if t[-1] > 0 else np.zeros_like(t)
    wind = np.clip(np.sin(np.pi * u / 0.6), 0, None) * (u < 0.6)
    release = np.clip((u - 0.6) / 0.15, 0, 1)
    pose[:, R_SHOULDER, 2] = ARMS_DOWN - np.deg2rad(110) * np.maximum(wind, 1 - release) * (u < 0.9)
    pose[:, R_SHOULDER, 0] = np.deg2rad(60) * wind - np.deg2rad(rng.uniform(70, 90)) * release * (1 - u)
    pose[:, R_ELBOW, 1] = np.deg2rad(90) * wind
    pose[:, SPINE2, 1] = np.deg2rad(25) * (wind - release * 0.6)


def _wave(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray) -> None:
    freq = rng.uniform(1.5, 2.5)
    pose[:, R_SHOULDER, 2] = ARMS_DOWN - np.deg2rad(rng.uniform(150, 165))
    pose[:, R_ELBOW, 2] = np.deg2rad(25) * np.sin(2 * np.pi * freq * t)


def _sit(t: np.ndarray, rng: np.random.Generator, pose: np.ndarray, root: np.ndarray) -> None:
    u = t / t[-1] if t[-1] > 0 else np.zeros_like(t)
    down = np.clip(u / 0.6, 0, 1)
    down = down * down * (3 - 2 * down)  # smoothstep
    for hip, knee in ((L_HIP, L_KNEE), (R_HIP, R_KNEE)):
        pose[:, hip, 0] = -np.deg2rad(90) * down
        pose[:, knee, 0] = np.deg2rad(90) * down
    root[:, 1] -= rng.uniform(0.4, 0.5) * down
    root[:, 2] -= 0.15 * down


def _approach_handshake(t: np.ndarray, rng: np.random.Generator, poses: np.ndarray, roots: np.ndarray) -> None:
    """Two persons 3 m apart walk toward each other, stop, shake right hands."""
    gap = rng.uniform(2.6, 3.2)
    stop = rng.uniform(0.65, 0.8)
    speed = rng.uniform(0.9, 1.2)
    travel = (gap - stop) / 2
    walking = t < travel / speed
    for p, sign in ((0, 1.0), (1, -1.0)):
        pose, root = poses[p], roots[p]
        _walk(t, rng, pose, root, speed=speed)
        pose[~walking, :, :] = _base_pose(int((~walking).sum()))
        root[:, 2] = np.minimum(root[:, 2], travel)
        root[:, 2] = sign * root[:, 2] + (0.0 if p == 0 else gap)
        if p == 1:
            pose[:, PELVIS, 1] = np.pi  # facing person 1
        shake = (~walking) * np.clip((t - travel / speed) / 0.5, 0, 1)
        pose[:, R_SHOULDER, 0] = -np.deg2rad(55) * shake
        pose[:, R_SHOULDER, 2] = ARMS_DOWN * (1 - 0.3 * shake)
        pose[:, R_ELBOW, 0] = np.deg2rad(10) * shake * np.sin(2 * np.pi * 2.0 * t)


GENERATORS = {"walk": _walk, "arm_raise": _arm_raise, "jump": _jump, "throw": _throw, "wave": _wave, "sit": _sit}


def generate(action: str, frames: int, fps: float = 30.0, seed: int = 0, stature: float = 1.7) -> Motion:
    """A clip of ``action`` (one of ``ACTIONS``): rotations, root and SMPL-24 joints."""
    from stages.geometry.kinematics import forward_kinematics
    from stages.geometry.rotations import axis_angle_to_matrix
    from schemas.skeletons import SMPL_24
    from stages.body.models import default_rest_offsets

    if action not in ACTIONS:
        raise ValueError(f"unknown synthetic action {action!r} (known: {', '.join(ACTIONS)})")
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64) / fps
    persons = 2 if action in TWO_PERSON_ACTIONS else 1
    poses = np.stack([_base_pose(frames) for _ in range(persons)])
    offsets = default_rest_offsets("smpl24", stature=stature * rng.uniform(0.92, 1.08))
    pelvis_height = -min(0.0, float(np.min(forward_kinematics(
        np.broadcast_to(np.eye(3), (24, 3, 3)), offsets, SMPL_24.parents)[:, 1])))
    roots = np.zeros((persons, frames, 3))
    roots[..., 1] = pelvis_height
    if action in TWO_PERSON_ACTIONS:
        _approach_handshake(t, rng, poses, roots)
    else:
        GENERATORS[action](t, rng, poses[0], roots[0])
    poses += rng.normal(scale=np.deg2rad(0.5), size=poses.shape)  # a little tremor, per clip
    joints = forward_kinematics(axis_angle_to_matrix(poses), offsets, SMPL_24.parents, roots)
    return Motion(action=action, fps=fps, axis_angle=poses, root=roots, joints=joints.astype(np.float32))


BANK_FRAMES = 300  # the longest release-shaped clip
BANK_SEEDS = 4  # bank clips per (action, fps)


@functools.lru_cache(maxsize=None)
def _bank(action: str, fps: float, seed: int) -> Motion:
    return generate(action, BANK_FRAMES, fps=fps, seed=seed)


def bank_window(action: str, frames: int, fps: float, rng: np.random.Generator) -> Motion:
    """A clip of ``frames`` frames cut from one of a few long clips of ``action`` made once per
    process, with its own start and jitter (0.5 mm on the joints, 0.1 degree on the rotations): what
    release-size synthetic sets use instead of :func:`generate`, at a fraction of its cost."""
    if not 1 <= frames <= BANK_FRAMES:
        raise ValueError(f"frames must be 1..{BANK_FRAMES}, got {frames}")
    bank = _bank(action, float(fps), int(rng.integers(BANK_SEEDS)))
    start = int(rng.integers(0, BANK_FRAMES - frames + 1))
    cut = slice(start, start + frames)
    root = bank.root[:, cut] - bank.root[:, start:start + 1] * np.array([1.0, 0.0, 1.0])  # start at the origin
    shift = (root - bank.root[:, cut])[:, :, None, :]
    joints = bank.joints[:, cut] + shift + rng.normal(scale=5e-4, size=(bank.joints.shape[0], frames, 24, 3))
    axis_angle = bank.axis_angle[:, cut] + rng.normal(scale=np.deg2rad(0.1), size=(bank.axis_angle.shape[0], frames, 24, 3))
    return Motion(action=action, fps=fps, axis_angle=axis_angle, root=root, joints=joints.astype(np.float32))


# -- windows of any length at any frame rate (release-size AMASS) ---------------------------------
LONG_BANK_FPS = 20.0  # the long bank clips' rate; windows are resampled from it
LONG_BANK_SECONDS = 96.0  # each long bank clip
LONG_BANK_SEEDS = 3  # long bank clips per action
LONG_WINDOW_MAX_SECONDS = 80.0  # the longest window :func:`long_window` cuts (speed jitter included)
_SEGMENT_FRAMES = (60, 161)  # 3-8 s generated segments, joined into a long bank clip
_BLEND_FRAMES = 10  # 0.5 s at 20 fps: each segment's start eased in from the previous segment's end
_SPEED = (0.9, 1.1)


@functools.lru_cache(maxsize=None)
def _long_bank(action: str, seed: int) -> Motion:
    """A :data:`LONG_BANK_SECONDS` clip of ``action`` at 20 fps: 3-8 s segments of the action's
    curves (as :func:`generate` draws them: base pose, action, tremor) joined end to end, the
    root's ground position carried on and the first 0.5 s of each segment eased in from the
    previous end pose; one stature and a single forward-kinematics pass for the whole clip."""
    from stages.geometry.kinematics import forward_kinematics
    from stages.geometry.rotations import axis_angle_to_matrix
    from schemas.skeletons import SMPL_24
    from stages.body.models import default_rest_offsets

    if action not in SINGLE_ACTIONS:
        raise ValueError(f"long bank clips exist for single-person actions ({', '.join(SINGLE_ACTIONS)}), "
                         f"got {action!r}")
    rng = np.random.default_rng([seed, SINGLE_ACTIONS.index(action), 20])
    offsets = default_rest_offsets("smpl24", stature=1.7 * rng.uniform(0.92, 1.08))
    pelvis_height = -min(0.0, float(np.min(forward_kinematics(
        np.broadcast_to(np.eye(3), (24, 3, 3)), offsets, SMPL_24.parents)[:, 1])))
    total = int(LONG_BANK_SECONDS * LONG_BANK_FPS)
    ease = np.arange(1, _BLEND_FRAMES + 1) / (_BLEND_FRAMES + 1)
    ease = (ease * ease * (3 - 2 * ease))[:, None]  # smoothstep
    rotations: list[np.ndarray] = []
    roots: list[np.ndarray] = []
    done = 0
    while done < total:
        frames = int(rng.integers(*_SEGMENT_FRAMES))
        t = np.arange(frames, dtype=np.float64) / LONG_BANK_FPS
        rot, root = _base_pose(frames), np.zeros((frames, 3))
        root[:, 1] = pelvis_height
        GENERATORS[action](t, rng, rot, root)
        rot += rng.normal(scale=np.deg2rad(0.5), size=rot.shape)
        if rotations:
            last_rot, last_root = rotations[-1][-1], roots[-1][-1]
            root[:, [0, 2]] += last_root[[0, 2]] - root[0, [0, 2]]
            rot[:_BLEND_FRAMES] = ease[:, :, None] * rot[:_BLEND_FRAMES] + (1 - ease[:, :, None]) * last_rot
            root[:_BLEND_FRAMES, 1] = ease[:, 0] * root[:_BLEND_FRAMES, 1] + (1 - ease[:, 0]) * last_root[1]
        rotations.append(rot)
        roots.append(root)
        done += frames
    rot = np.concatenate(rotations)[:total]
    root = np.concatenate(roots)[:total]
    joints = forward_kinematics(axis_angle_to_matrix(rot), offsets, SMPL_24.parents, root)
    return Motion(action=action, fps=LONG_BANK_FPS, axis_angle=rot[None], root=root[None],
                  joints=joints.astype(np.float32)[None])


def long_window(action: str, frames: int, fps: float, rng: np.random.Generator) -> Motion:
    """A clip of ``frames`` frames at any ``fps`` (up to :data:`LONG_WINDOW_MAX_SECONDS` long), cut
    from one of a few long 20-fps clips of ``action`` (made once per process) and resampled by
    linear interpolation of the local axis-angle rotations, root and joints, with its own start,
    playback speed (0.9-1.1x) and jitter (0.5 mm on the joints, 0.1 degree on the rotations); the
    root starts at the origin on the ground plane. :func:`bank_window` for any length: a few
    milliseconds per thousand frames. (Interpolating axis-angle componentwise is exact for the
    procedural single-axis joint curves and close for the others: the angles are small.)"""
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if (frames - 1) / fps > LONG_WINDOW_MAX_SECONDS:
        raise ValueError(f"a window of {frames} frames at {fps:g} fps is longer than {LONG_WINDOW_MAX_SECONDS:g} s")
    bank = _long_bank(action, int(rng.integers(LONG_BANK_SEEDS)))
    n = bank.frames
    step = float(rng.uniform(*_SPEED)) * LONG_BANK_FPS / fps  # bank frames per output frame
    start = float(rng.uniform(0.0, n - 1 - step * (frames - 1)))
    u = start + step * np.arange(frames)
    i0 = np.minimum(u.astype(np.int64), n - 2)
    w = (u - i0)[:, None]

    def lerp(a: np.ndarray) -> np.ndarray:
        flat = a.reshape(n, -1)
        lo = flat[i0]
        return lo + w * (flat[i0 + 1] - lo)

    root = lerp(bank.root[0])
    origin = root[0] * np.array([1.0, 0.0, 1.0])
    root -= origin
    axis_angle = lerp(bank.axis_angle[0]).reshape(frames, 24, 3)
    axis_angle += rng.normal(scale=np.deg2rad(0.1), size=axis_angle.shape)
    joints = lerp(bank.joints[0]).reshape(frames, 24, 3) - origin
    joints += rng.normal(scale=5e-4, size=joints.shape)
    return Motion(action=action, fps=fps, axis_angle=axis_angle[None], root=root[None],
                  joints=joints.astype(np.float32)[None])
