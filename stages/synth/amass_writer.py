"""Writers of AMASS's native ``.npz`` layouts, and a synthetic AMASS folder from procedural motion.

* :func:`write_amass_npz`: one motion file, SMPL+H G (``*_poses.npz``) or SMPL-X G
  (``*_stageii.npz``), with the keys, dtypes and 0-d scalars of the real files
  (shared/docs/sources.md §4.2, checked on the two official samples for SMPL+H G).
* :func:`write_shape_npz`: a subject ``shape.npz`` (betas and gender, no motion).
* :func:`synth_amass`: ``root/amass/<Dataset>/<subject>/<name>_poses.npz`` plus a couple of
  ``_stageii.npz`` files and one ``shape.npz`` per subject, from ``stages.synth.motion``.

Bytes are deterministic by construction, not by numpy version: :func:`write_npz_deterministic`
writes the members in the given order, uncompressed like the real files, with a fixed 1980-01-01
timestamp. (numpy 2.4's ``np.savez`` on Python 3.11 happens to do the same, as ``ZipFile.open``
defaults the date; older numpy stamped the time of writing: the official samples carry 2019
dates.) The same inputs give the same bytes.
"""

from __future__ import annotations

import io
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stages.readers.amass import DMPL_COMPONENTS, GENDERS, POSE_WIDTH, SPLIT_KEYS, split_poses

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_FRAMERATE_KEY = {"smplh": "mocap_framerate", "smplx": "mocap_frame_rate"}  # the releases' spellings
NUM_BETAS = 16  # AMASS's SMPL+H betas (sources.md §4.2)


def write_npz_deterministic(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """An ``np.load``-able ``.npz`` whose bytes depend only on ``arrays`` (order kept)."""
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            arr = np.asarray(value)
            if arr.dtype.hasobject:
                raise TypeError(f"{name}: object arrays would need pickle")
            buf = io.BytesIO()
            # not np.ascontiguousarray: it turns a 0-d array into shape (1,)
            np.lib.format.write_array(buf, arr if arr.flags.c_contiguous else arr.copy(order="C"),
                                      allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.create_system = 3  # unix, as the official samples
            info.external_attr = 0o100600 << 16  # a regular file, rw-------
            zf.writestr(info, buf.getvalue())


def _gender_array(gender: str, as_bytes: bool) -> np.ndarray:
    if gender not in GENDERS:
        raise ValueError(f"gender must be one of {', '.join(GENDERS)}, got {gender!r}")
    return np.array(gender.encode("ascii")) if as_bytes else np.array(gender)


def _frames(value: Any, name: str, frames: int | None, width: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != width or arr.shape[0] == 0 or (frames is not None and arr.shape[0] != frames):
        want = f"({'T' if frames is None else frames}, {width})"
        raise ValueError(f"{name} must be {want} with T >= 1, got {arr.shape}")
    return arr


def write_amass_npz(path: str | os.PathLike, poses: np.ndarray, trans: np.ndarray, betas: np.ndarray, gender: str,
                    fps: float, layout: str = "smplh", gender_as_bytes: bool = False, dmpls: np.ndarray | None = None,
                    framerate_key: str | None = None, markers: np.ndarray | None = None,
                    marker_labels: list[str] | None = None) -> None:
    """One AMASS motion file with the native keys: float64 arrays, a 0-d ``gender`` ('<U', or '|S'
    with ``gender_as_bytes``) and a 0-d float64 frame rate under ``framerate_key`` (default: the
    layout's own spelling). SMPL+H: ``poses`` (T, 156), optional ``dmpls`` (T, 8) and markers
    (``marker_data`` (T, M, 3), ``marker_labels`` (M,) bytes, as in the official samples). SMPL-X:
    ``poses`` (T, 165) plus the split keys, ``surface_model_type`` "smplx" and ``mocap_time_length``
    (T / fps) [S: third-party loaders of stage-ii files]."""
    if layout not in POSE_WIDTH:
        raise ValueError(f"layout must be one of {', '.join(POSE_WIDTH)}, got {layout!r}")
    poses = _frames(poses, "poses", None, POSE_WIDTH[layout])
    frames = poses.shape[0]
    trans = _frames(trans, "trans", frames, 3)
    betas = np.asarray(betas, dtype=np.float64)
    if betas.ndim != 1 or betas.shape[0] == 0:
        raise ValueError(f"betas must be (B,) with B >= 1, got {betas.shape}")
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    key = framerate_key or _FRAMERATE_KEY[layout]
    if key not in _FRAMERATE_KEY.values():
        raise ValueError(f"framerate_key must be one of {', '.join(_FRAMERATE_KEY.values())}, got {key!r}")
    gender_arr = _gender_array(gender, gender_as_bytes)
    rate = np.array(fps, dtype=np.float64)
    if layout == "smplh":
        arrays: dict[str, np.ndarray] = {"poses": poses, "gender": gender_arr, key: rate, "betas": betas}
        if markers is not None:
            markers = np.asarray(markers, dtype=np.float64)
            if markers.ndim != 3 or markers.shape[0] != frames or markers.shape[2] != 3:
                raise ValueError(f"markers must be ({frames}, M, 3), got {markers.shape}")
            arrays["marker_data"] = markers
        if dmpls is not None:
            arrays["dmpls"] = _frames(dmpls, "dmpls", frames, DMPL_COMPONENTS)
        if marker_labels is not None:
            if markers is None or len(marker_labels) != markers.shape[1]:
                raise ValueError("marker_labels needs markers with one label per marker")
            arrays["marker_labels"] = np.array([str(m).encode("ascii") for m in marker_labels])
        arrays["trans"] = trans
    else:
        if dmpls is not None or markers is not None:
            raise ValueError("dmpls and markers are written for the smplh layout only")
        arrays = {"gender": gender_arr, "surface_model_type": np.array("smplx"), key: rate,
                  "mocap_time_length": np.array(frames / fps, dtype=np.float64), "trans": trans, "poses": poses,
                  "betas": betas}
        arrays.update({name: poses[:, cols].copy() for name, cols in SPLIT_KEYS.items()})
    write_npz_deterministic(path, arrays)


def write_shape_npz(path: str | os.PathLike, betas: np.ndarray, gender: str, gender_as_bytes: bool = False) -> None:
    """A subject ``shape.npz``: ``betas`` (B,) float64 and a 0-d ``gender``; no motion [I: key set]."""
    betas = np.asarray(betas, dtype=np.float64)
    if betas.ndim != 1 or betas.shape[0] == 0:
        raise ValueError(f"betas must be (B,) with B >= 1, got {betas.shape}")
    write_npz_deterministic(path, {"betas": betas, "gender": _gender_array(gender, gender_as_bytes)})


# -- a synthetic AMASS folder ---------------------------------------------------------------------
# z-up world (AMASS) from the y-up canonical frame: the inverse of schemas.clip.FRAMES["z_up"],
# a +90 degree rotation about x (canonical y, up, becomes z; canonical +z, forward, becomes -y).
Z_UP_FROM_CANONICAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# (dataset, subject, stem, raw fps, layout, gender as bytes, frame-rate key or None, action).
# Folder and naming patterns follow the real release (sources.md §4.1 counts, BABEL feat_p): the
# names are ours. The first six cover every frame rate, both gender encodings and both key
# spellings; 250 fps is Eyes_Japan's rate, the float32-rounded rates are SSM_synced's. The CMU
# stage-ii file is the same sequence as the first one at another rate (amass issue #49 [S]).
PLAN: tuple[tuple[str, str, str, float, str, bool, str | None, str], ...] = (
    ("CMU", "01", "01_01", 120.0, "smplh", False, None, "walk"),
    ("KIT", "3", "walking_slow01", 100.0, "smplh", True, None, "walk"),
    ("Eyes_Japan_Dataset", "kudo", "jump-02-side hop-kudo", 250.0, "smplh", False, None, "jump"),
    ("SSM_synced", "20160930_50032", "hop_sync", 120.00004577636719, "smplh", True, None, "jump"),
    ("CMU", "01", "01_01", 60.0, "smplx", False, None, "walk"),
    ("SSM_synced", "20160330_03333", "arm_circles", 59.9999885559082, "smplh", False, "mocap_frame_rate",
     "arm_raise"),
    ("TotalCapture", "s1", "walking1", 60.0, "smplh", True, None, "walk"),
    ("MPI_HDM05", "bk", "HDM_bk_01-01_01_120", 120.0, "smplh", False, None, "throw"),
    ("Transitions_mocap", "mazen_c3d", "walk_jump", 120.0, "smplh", True, None, "jump"),
    ("BioMotionLab_NTroje", "rub001", "0001_waving1", 120.0, "smplh", False, None, "wave"),
    ("KIT", "3", "walking_slow01", 100.0, "smplx", True, "mocap_framerate", "walk"),
    ("ACCAD", "Female1General_c3d", "A1 - Stand to sit", 120.0, "smplh", False, None, "sit"),
)
MIN_SECONDS, MAX_SECONDS = 4.0, 6.0  # HumanML3D trims up to 3 s of lead-in (sources.md §4.2)
_SUFFIX = {"smplh": "_poses.npz", "smplx": "_stageii.npz"}


def _seed(*parts: object) -> list[int]:
    """A seed sequence from names: stable across runs and platforms (crc32, not ``hash``)."""
    return [zlib.crc32("/".join(str(p) for p in parts).encode("utf-8"))]


def _subject(seed: int, dataset: str, subject: str) -> tuple[np.ndarray, str]:
    rng = np.random.default_rng([seed, *_seed("subject", dataset, subject)])
    return rng.normal(scale=1.0, size=NUM_BETAS), ("female", "male")[int(rng.integers(2))]


def _hand_curl(frames: int, fps: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(T, 45) left and right hand poses: every finger joint flexed about the rest z axis (toward
    the palm: negative on the left hand, positive on the right), gently varying; thumbs half as much."""
    t = np.arange(frames) / fps
    curl = rng.uniform(0.1, 0.3) + 0.05 * np.sin(2 * np.pi * rng.uniform(0.2, 0.5) * t)
    weight = np.ones(15)
    weight[12:] = 0.5  # thumb joints
    left = np.zeros((frames, 15, 3))
    left[:, :, 2] = -curl[:, None] * weight
    right = left.copy()
    right[:, :, 2] *= -1.0
    return left.reshape(frames, 45), right.reshape(frames, 45)


def amass_poses_from_motion(axis_angle: np.ndarray, pelvis: np.ndarray, layout: str, fps: float,
                            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(poses (T, 156|165), trans (T, 3)) in AMASS's z-up world from one person's SMPL-24 motion
    in the y-up canonical frame: the root orientation is turned into the z-up world, body joints
    1-21 are copied, SMPL-24's two hand joints dropped, fingers get a small curl (and SMPL-X a
    slight jaw opening, eyes still). ``trans`` is the pelvis position, as if the template pelvis
    sat at the model origin (the default skeleton's convention)."""
    from stages.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    frames = axis_angle.shape[0]
    root = matrix_to_axis_angle(Z_UP_FROM_CANONICAL @ axis_angle_to_matrix(axis_angle[:, 0]))
    poses = np.zeros((frames, POSE_WIDTH[layout]))
    blocks = split_poses(poses, layout)
    blocks["root"][:] = root
    blocks["body"][:] = axis_angle[:, 1:22].reshape(frames, 63)
    blocks["left_hand"][:], blocks["right_hand"][:] = _hand_curl(frames, fps, rng)
    if layout == "smplx":
        blocks["jaw"][:, 0] = rng.uniform(0.02, 0.08)
    trans = pelvis @ Z_UP_FROM_CANONICAL.T
    return poses, trans


def _dmpls(frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(frames)[:, None] / fps
    return 0.3 * rng.normal(size=DMPL_COMPONENTS) * np.sin(2 * np.pi * rng.uniform(0.5, 2.0, DMPL_COMPONENTS) * t
                                                          + rng.uniform(0, 2 * np.pi, DMPL_COMPONENTS))


def synth_amass(root: Path, n_clips: int, seed: int) -> dict[str, Any]:
    """``n_clips`` motion files (cycling :data:`PLAN`; repeats get a ``_NN`` suffix) and one
    ``shape.npz`` per subject under ``root/amass``. Every clip lasts 4-6 s. Returns ``folder``,
    ``files`` (every ``.npz`` written, shape files included), ``shape_files`` and ``clips``: per
    motion file ``rel``, ``fps`` (raw), ``frames``, ``dataset``, ``subject``, ``action`` and
    ``layout``, sorted by ``rel``."""
    from stages.synth import motion as mo

    if n_clips < 0:
        raise ValueError(f"n_clips must be >= 0, got {n_clips}")
    folder = Path(root) / "amass"
    clips, subjects = [], {}
    for i in range(n_clips):
        dataset, subject, stem, fps, layout, as_bytes, key, action = PLAN[i % len(PLAN)]
        if i >= len(PLAN):
            stem = f"{stem}_{i // len(PLAN) + 1:02d}"
        rel = f"{dataset}/{subject}/{stem}{_SUFFIX[layout]}"
        # One motion per sequence: a stage-ii file replays its SMPL+H twin's motion at its own rate.
        motion_rng = np.random.default_rng([seed, *_seed("motion", dataset, subject, stem)])
        seconds = motion_rng.uniform(MIN_SECONDS, MAX_SECONDS)
        motion_seed = int(motion_rng.integers(2**31))
        frames = int(np.ceil(seconds * fps))
        m = mo.generate(action, frames, fps=fps, seed=motion_seed)
        rng = np.random.default_rng([seed, *_seed("file", rel)])
        poses, trans = amass_poses_from_motion(m.axis_angle[0], m.joints[0, :, 0].astype(np.float64), layout, fps,
                                               rng)
        betas, gender = subjects.setdefault((dataset, subject), _subject(seed, dataset, subject))
        write_amass_npz(folder / rel, poses, trans, betas, gender, fps, layout=layout, gender_as_bytes=as_bytes,
                        dmpls=_dmpls(frames, fps, rng) if layout == "smplh" else None, framerate_key=key)
        clips.append({"rel": rel, "fps": fps, "frames": frames, "dataset": dataset, "subject": subject,
                      "action": action, "layout": layout})
    for (dataset, subject), (betas, gender) in sorted(subjects.items()):
        write_shape_npz(folder / dataset / subject / "shape.npz", betas, gender)
    return {"folder": str(folder), "files": len(clips) + len(subjects), "shape_files": len(subjects),
            "clips": sorted(clips, key=lambda c: c["rel"])}


__all__ = ["write_npz_deterministic", "write_amass_npz", "write_shape_npz", "amass_poses_from_motion",
           "synth_amass", "PLAN", "Z_UP_FROM_CANONICAL"]
