"""Writers of Human3.6M's native layouts, and a synthetic Human3.6M built with them.

* :func:`write_expmap_txt` - the motion-prediction exp-map text file: 99 values per line, each
  ``"%.7f"`` (so tiny negatives print as ``-0.0000000``, as in the real files), comma-separated,
  LF line ends, a final LF (checked against the real S1/walking_1.txt: re-formatting its parsed
  rows this way gives its bytes back).
* :func:`write_d3_positions_cdf` - a D3_Positions CDF: zVariable ``Pose``, CDF_DOUBLE, one record
  of dims (N, 96), read back as (1, N, 96) (sources.md §5.2; dtype as the brief gives it, not
  checked on a real file). Little-endian (IBM PC) encoding, no compression, no checksum: the
  bytes depend only on the data.
* :func:`write_videopose3d_npz` - ``data_3d_h36m.npz`` as VideoPose3D's prepare script writes
  it: ``np.savez_compressed(path, positions_3d={subject: {action: (N, 32, 3) float32 m}})``,
  whose member is a pickled 0-d object array (numpy's zip entries carry a fixed 1980 date, so
  the bytes are reproducible).
* :func:`synth_h36m` - exp-map files, D3 CDFs and the VideoPose3D npz of the same synthetic takes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stages.readers.h36m import ACTIONS, FPS, NUM_COLUMNS, NUM_JOINTS, SPLITS, parse_expmap_text
from stages.readers.h36m_positions import (VIDEOPOSE3D_DROPPED, d3_file_stem, parse_take, videopose3d_key)
from stages.synth.release_scale import release_count

__all__ = [
    "CONSTANT_COLUMNS", "INTERNAL_TO_WORLD", "ROOT_HEIGHT_MM", "expmap_text", "write_expmap_txt",
    "write_d3_positions_cdf", "write_videopose3d_npz", "internal_to_world_mm", "expmap_motion", "synth_h36m",
]

# sources.md §5.1: the 45 columns that are constant (-0.0000000) in the real files.
CONSTANT_COLUMNS = (10, 11, 16, 17, 18, 19, 20, 25, 26, 31, 32, 33, 34, 35, 48, 49, 50, 58, 59,
                    *range(63, 75), 82, 83, *range(87, 99))
# Expmap internal axes (y up, toes +z, left +x) -> D3 world (z up): +90 degrees about x, the
# inverse of schemas.clip.FRAMES["z_up"], so a synthetic D3 record mapped to canonical is the
# exp-map FK plus (0, ROOT_HEIGHT_MM / 1000, 0).
INTERNAL_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
# Hips height of the synthetic world: the rest leg length (sources.md §6.5 offsets of joints 2, 3).
ROOT_HEIGHT_MM = 442.894612 + 454.206447
SUBJECTS = tuple(sorted((s for group in SPLITS.values() for s in group), key=lambda s: int(s[1:])))
_COLLAR, _ARM_DOWN = np.pi / 2 + 0.2, np.pi / 2 - 0.35 # rad about z: collar, then upper arm (sum < pi: arm out)
_WALKING = ("walking", "walkingdog", "walkingtogether")
_SITTING = ("sitting", "sittingdown")
# Takes every synthetic set starts with, for the naming quirks: S1's spellings, a numbered file
# that is subaction 2 / an unnumbered one that is subaction 1, and the take VideoPose3D drops.
_FIRST_TAKES = (("S1", "walking", 1), ("S1", "takingphoto", 2), ("S11", "directions", 2), ("S1", "eating", 1),
                ("S5", "sittingdown", 1), ("S1", "walkingdog", 1))


# --------------------------------------------------------------------------------------------------
# file writers
# --------------------------------------------------------------------------------------------------

def expmap_text(rows) -> bytes:
    """(T, 99) finite rows -> the file's bytes (``%.7f``, commas, LF, final LF)."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != NUM_COLUMNS or rows.shape[0] == 0:
        raise ValueError(f"exp-map rows must be (T, {NUM_COLUMNS}) with T >= 1, got {rows.shape}")
    if not np.isfinite(rows).all():
        raise ValueError("exp-map rows must be finite")
    return "".join(",".join("%.7f" % v for v in row) + "\n" for row in rows.tolist()).encode("ascii")


def write_expmap_txt(path: str | os.PathLike, rows) -> None:
    """Write ``S*/<action>_<n>.txt`` (parent folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(expmap_text(rows))


def write_d3_positions_cdf(path: str | os.PathLike, positions_mm) -> None:
    """Write a D3_Positions ``.cdf`` from (N, 32, 3) positions in mm (world frame)."""
    from cdflib.cdfwrite import CDF

    arr = np.asarray(positions_mm, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3) or arr.shape[0] == 0:
        raise ValueError(f"positions must be (N, {NUM_JOINTS}, 3) with N >= 1, got {arr.shape}")
    path = Path(path)
    if path.suffix != ".cdf":
        raise ValueError(f"{path}: a D3_Positions file name ends in .cdf")
    path.parent.mkdir(parents=True, exist_ok=True)
    n = arr.shape[0]
    cdf = CDF(path, cdf_spec={"Majority": "row_major", "Encoding": CDF.IBMPC_ENCODING, "Checksum": False},
              delete=True)
    try:
        cdf.write_var({"Variable": "Pose", "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1, "Rec_Vary": True,
                       "Dim_Sizes": [n, 3 * NUM_JOINTS], "Compress": 0},
                      var_data=np.ascontiguousarray(arr.reshape(1, n, 3 * NUM_JOINTS)))
    finally:
        cdf.close()


def write_videopose3d_npz(path: str | os.PathLike, positions: Mapping[str, Mapping[str, Any]]) -> None:
    """Write ``data_3d_h36m.npz`` from ``{subject: {action key: (N, 32, 3) metres}}``. Subjects are
    written in number order and actions sorted; keys must be names the reader accepts."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for subject in sorted(positions, key=lambda s: (len(s), s)):
        out[subject] = {}
        for key in sorted(positions[subject]):
            parse_take(subject, key)
            arr = np.asarray(positions[subject][key], dtype=np.float32)
            if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3) or arr.shape[0] == 0:
                raise ValueError(f"positions[{subject!r}][{key!r}] must be (N, {NUM_JOINTS}, 3), got {arr.shape}")
            out[subject][key] = arr
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, positions_3d=out)


def internal_to_world_mm(joints_m) -> np.ndarray:
    """Exp-map FK joints (..., 3) in metres, internal axes -> synthetic D3 world, mm."""
    world = np.asarray(joints_m, dtype=np.float64) @ INTERNAL_TO_WORLD.T * 1000.0
    world[..., 2] += ROOT_HEIGHT_MM
    return world


# --------------------------------------------------------------------------------------------------
# synthetic motion
# --------------------------------------------------------------------------------------------------

def _mirror(w: np.ndarray) -> np.ndarray:
    """A right-side exp map -> the left side's under the x -> -x reflection: (x, -y, -z)."""
    return w * np.array([1.0, -1.0, -1.0])


def _arm(swing: np.ndarray) -> np.ndarray:
    """Right upper-arm exp maps: after the collar (rest +y turned to -x, slightly down) the arm
    hangs down and a little out, swung forward by ``swing`` rad. The files' exp maps act on row
    vectors, so w = -(the column-convention rotation vector)."""
    from stages.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    down = axis_angle_to_matrix(np.array([0.0, 0.0, _ARM_DOWN]))
    swing_m = axis_angle_to_matrix(np.stack([swing, 0 * swing, 0 * swing], -1))
    return -matrix_to_axis_angle(down @ swing_m)


def _right_side(psi: np.ndarray, amp: float, sit: bool) -> dict[int, np.ndarray]:
    """Exp maps (T, 3) of the right limbs at gait phase ``psi`` (joints of sources.md §6.5)."""
    s, c = np.sin(psi), np.cos(psi)
    z = 0 * psi
    hip_bias, knee_bias = (1.2, 1.3) if sit else (0.25, 0.35)
    return {
        1: np.stack([hip_bias + 0.35 * amp * s, -0.05 + 0.05 * amp * s, -0.03 + 0.02 * amp * c], -1),  # RightUpLeg
        2: np.stack([-(knee_bias + 0.3 * amp * (1 + np.sin(psi + np.pi / 3))), z, z], -1),  # RightLeg: flexion only
        3: np.stack([0.1 * amp * c, 0.03 * s, 0.02 * c], -1),  # RightFoot
        4: np.stack([0.2 + 0.1 * amp * s, z, z], -1),  # RightToeBase
        24: np.stack([0.02 * s, 0.02 * c, -_COLLAR + 0.02 * c], -1),  # RightShoulder: collar to the right
        25: _arm(-0.35 * amp * s),  # RightArm: swings against the right leg
        26: np.stack([-(0.3 + 0.15 * amp * (1 + s)), z, z], -1),  # RightForeArm: flexion only
        27: np.stack([0.05 * s, 0.05 * c, 0.03 * s], -1),  # RightHand
    }


def expmap_motion(action: str, frames: int, rng: np.random.Generator) -> np.ndarray:
    """(T, 99) raw exp-map rows: a gait-like cycle on legs and arms (full for the walking actions,
    damped for the others; hips and knees bent for sitting), small spine and head sway, root
    increments forward (+z, mm per frame) with a slow turn; row 0 is zero and the 45 columns
    :data:`CONSTANT_COLUMNS` are -0.0, as in the real files."""
    if action not in ACTIONS:
        raise ValueError(f"unknown Human3.6M action {action!r}")
    walking, sit = action in _WALKING, action in _SITTING
    amp = 1.0 if walking else float(rng.uniform(0.2, 0.4))
    speed = float(rng.uniform(11.5, 13.5)) if walking else float(rng.uniform(0.0, 2.0))
    phi = 2 * np.pi * rng.uniform(0.85, 1.0) * np.arange(frames) / FPS + rng.uniform(0, 2 * np.pi)
    yaw = float(rng.uniform(-0.004, 0.004))
    s, c, s2 = np.sin(phi), np.cos(phi), np.sin(2 * phi)
    rows = np.zeros((frames, NUM_COLUMNS))
    rows[:, 0:3] = np.stack([1.0 * c, 0.8 * s2, speed + 1.5 * amp * s2], -1)
    rows[:, 3:6] = np.stack([0.002 * s2, yaw + 0.003 * amp * s, 0.002 * c], -1)
    rows[0, 0:6] = 0.0
    joints = _right_side(phi, amp, sit)
    joints.update({j + (5 if j < 5 else -8): _mirror(w) for j, w in _right_side(phi + np.pi, amp, sit).items()})
    lean = 0.3 if sit else 0.0
    joints.update({
        11: np.stack([lean + 0.02 * amp * s2, 0.03 * amp * s, 0.01 * c], -1),  # Spine
        12: np.stack([0.01 * s2, 0.02 * amp * s, 0.01 * c], -1),  # Spine1
        13: np.stack([0.03 * s2, -0.02 * s, 0.01 * c], -1),  # Neck
        14: np.stack([-lean - 0.02 * s2, 0.02 * s, 0.01 * c], -1),  # Head
    })
    for j, w in joints.items():
        rows[:, 3 * j + 3: 3 * j + 6] = w
    rows[:, list(CONSTANT_COLUMNS)] = -0.0
    return rows


def _plan(n_clips: int, rng: np.random.Generator) -> list[tuple[str, str, int]]:
    takes = [(s, a, k) for s in SUBJECTS for a in ACTIONS for k in (1, 2)]
    if not 1 <= n_clips <= len(takes):
        raise ValueError(f"n_clips must be 1..{len(takes)} (7 subjects x 15 actions x 2), got {n_clips}")
    rest = [takes[i] for i in rng.permutation(len(takes)) if takes[i] not in _FIRST_TAKES]
    return (list(_FIRST_TAKES) + rest)[:n_clips]


RELEASE_TAKES = 210  # 7 subjects x 15 actions x 2 sub-takes
RELEASE_FRAMES = (1000, 5001)  # [I] frames per take at 50 fps (20 s to 100 s), uniform


def synth_h36m_release(root: Path, scale: float, seed: int = 0) -> dict[str, Any]:
    """``motionpipe synth --scale F --sources h36m``: ``round(F * 210)`` of the release's takes at
    release-like lengths, in the same three layouts as :func:`synth_h36m`."""
    info = synth_h36m(root, release_count(scale, RELEASE_TAKES), seed, frames=RELEASE_FRAMES)
    base = Path(root) / "h36m"
    info["bytes"] = sum(p.stat().st_size for p in base.rglob("*") if p.is_file())
    return {k: v for k, v in info.items() if not isinstance(v, list)}


def synth_h36m(root: Path, n_clips: int, seed: int, frames: tuple[int, int] = (100, 201)) -> dict[str, Any]:
    """Write, for ``n_clips`` takes, ``root/h36m/dataset/S*/<action>_<n>.txt``,
    ``root/h36m/S*/MyPoseFeatures/D3_Positions/<official name>.cdf`` (the exp-map rows' correct FK,
    as parsed back from the text, in the world of :func:`internal_to_world_mm`) and
    ``root/h36m/data_3d_h36m.npz`` (the same positions in metres, VideoPose3D's renames and drop
    applied). Each take has ``frames[0]`` to ``frames[1] - 1`` frames. The same seed gives the same
    bytes."""
    from stages.readers.h36m import correct_fk

    rng = np.random.default_rng(seed)
    base = Path(root) / "h36m"
    videopose3d: dict[str, dict[str, np.ndarray]] = {}
    clips, dropped = [], []
    for subject, action, sub in _plan(n_clips, rng):
        text = expmap_text(expmap_motion(action, int(rng.integers(*frames)), rng))
        txt = base / "dataset" / subject / f"{action}_{sub}.txt"
        txt.parent.mkdir(parents=True, exist_ok=True)
        txt.write_bytes(text)
        joints_m = correct_fk(parse_expmap_text(text, txt.name))[0]
        world_mm = internal_to_world_mm(joints_m)
        write_d3_positions_cdf(base / subject / "MyPoseFeatures" / "D3_Positions"
                               / f"{d3_file_stem(subject, action, sub)}.cdf", world_mm)
        clip_id = f"{subject}_{action}_{sub}"
        clips.append(clip_id)
        if (subject, action, sub) in VIDEOPOSE3D_DROPPED:
            dropped.append(clip_id)
        else:
            videopose3d.setdefault(subject, {})[videopose3d_key(subject, action, sub)] = world_mm / 1000.0
    write_videopose3d_npz(base / "data_3d_h36m.npz", videopose3d)
    return {"expmap_root": str(base / "dataset"), "d3_root": str(base), "videopose3d": str(base / "data_3d_h36m.npz"),
            "clips": sorted(clips), "files": 2 * len(clips) + 1, "videopose3d_dropped": sorted(dropped)}
