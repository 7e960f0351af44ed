"""``motionpipe synth``: whole synthetic raw datasets in each source's exact native format.

Motion comes from ``stages.synth.motion`` (SMPL-24, a different motion per action class); the
per-source writers lay it out as the real release does. Joint sets a source has and SMPL-24
lacks (Kinect's hand tips, SPIN's face points) are placed next to the nearest SMPL joint: the
files are real in format, approximate in anatomy. Everything derives from ``seed``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo

SOURCES = ("humanact12", "uestc", "ntu", "amass", "babel", "humanml3d", "h36m")
# Written only when asked for: ExPose outputs + Kinect files + videos for the Xpose DAGs (own folder).
EXTRA_SOURCES = ("xpose",)
# Sources written over another's clips: BABEL annotates AMASS; HumanML3D indexes AMASS + HumanAct12.
NEEDS = {"babel": ("amass",), "humanml3d": ("amass", "humanact12")}

# Our procedural actions in each source's label space (documented names in the readers).
HUMANACT12_FINE = {"walk": 201, "jump": 402, "sit": 701, "throw": 1201, "arm_raise": 604, "wave": 1001}
UESTC_ACTION = {"walk": 1, "jump": 7, "sit": 3, "throw": 12, "arm_raise": 29, "wave": 18}

# SPIN-49 joint -> nearest SMPL-24 joint (by name; face and foot points reuse head and feet).
_SPIN_FROM_SMPL = {
    "Nose": 15, "Neck": 12, "RShoulder": 17, "RElbow": 19, "RWrist": 21, "LShoulder": 16, "LElbow": 18,
    "LWrist": 20, "MidHip": 0, "RHip": 2, "RKnee": 5, "RAnkle": 8, "LHip": 1, "LKnee": 4, "LAnkle": 7,
    "REye": 15, "LEye": 15, "REar": 15, "LEar": 15, "LBigToe": 10, "LSmallToe": 10, "LHeel": 7,
    "RBigToe": 11, "RSmallToe": 11, "RHeel": 8, "rankle": 8, "rknee": 5, "rhip": 2, "lhip": 1, "lknee": 4,
    "lankle": 7, "rwrist": 21, "relbow": 19, "rshoulder": 17, "lshoulder": 16, "lelbow": 18, "lwrist": 20,
    "neck(LSP)": 12, "headtop(LSP)": 15, "pelvis(MPII)": 0, "thorax(MPII)": 9, "spine(H36M)": 6,
    "jaw(H36M)": 15, "head(H36M)": 15, "nose": 15, "leye": 15, "reye": 15, "lear": 15, "rear": 15,
}
_HEAD_TOP = 0.1  # metres above the SMPL head joint for SPIN's head-top point


def smpl_to_spin49(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) SMPL joints -> (..., 49, 3) approximate SPIN-49 joints."""
    from schemas.skeletons import SPIN_49

    out = joints[..., [_SPIN_FROM_SMPL[name] for name in SPIN_49.names], :].copy()
    top = SPIN_49.names.index("headtop(LSP)")
    out[..., top, 1] += _HEAD_TOP
    return out


def release_count(scale: float, total: int) -> int:
    """How many of a release's ``total`` items ``synth --scale`` writes: ``round(scale * total)``,
    at least one; ``scale`` must be in (0, 1]."""
    if not 0 < scale <= 1:
        raise ValueError(f"--scale must be in (0, 1], got {scale}")
    return max(1, round(scale * total))


def release_subset(scale: float, total: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of a seeded random :func:`release_count` of a release's ``total`` items."""
    return np.sort(rng.permutation(total)[:release_count(scale, total)])


def _clip_plan(n_clips: int, actions: tuple[str, ...], rng: np.random.Generator) -> list[tuple[str, int, int]]:
    """(action, frames, seed) per clip: actions cycle so every class appears."""
    return [(actions[i % len(actions)], int(rng.integers(60, 121)), int(rng.integers(2**31)))
            for i in range(n_clips)]


def synth_humanact12(root: Path, n_clips: int, seed: int) -> dict[str, Any]:
    """The raw Action2Motion folder and ACTOR's ``humanact12poses.pkl``, from the same motions."""
    from stages.readers.humanact12 import FPS
    from stages.synth.humanact12_writer import write_actor_pickle, write_raw_folder

    rng = np.random.default_rng(seed)
    clips, poses, joints3d, ys = [], [], [], []
    for i, (action, frames, clip_seed) in enumerate(_clip_plan(n_clips, tuple(HUMANACT12_FINE), rng)):
        m = mo.generate(action, frames, fps=FPS, seed=clip_seed)
        fine = HUMANACT12_FINE[action]
        clips.append({"joints": m.joints[0].astype(np.float64), "performer": 1 + i % 12, "group": 1 + (i // 12) % 3,
                      "repetition": 1 + (i // 36) % 4, "action": fine, "start_frame": 10 * i})
        poses.append(m.axis_angle[0].reshape(frames, 72))
        joints3d.append(m.joints[0].astype(np.float64))
        ys.append(fine // 100 - 1)
    names = write_raw_folder(root / "humanact12", clips)
    write_actor_pickle(root / "HumanAct12Poses" / "humanact12poses.pkl", poses, joints3d, ys)
    return {"raw_folder": str(root / "humanact12"), "files": len(names),
            "pickle": str(root / "HumanAct12Poses" / "humanact12poses.pkl"), "names": sorted(names)}


def synth_uestc(root: Path, n_clips: int, seed: int) -> dict[str, Any]:
    """The ACTOR UESTC folder (info/*.txt + vibe_cache_refined.pkl); includes side-2 view-8
    videos, which the reader drops, as the real release does."""
    from stages.synth.uestc_writer import sorted_by_name, write_uestc_actor

    rng = np.random.default_rng(seed)
    videos = []
    for i, (action, frames, clip_seed) in enumerate(_clip_plan(n_clips, tuple(UESTC_ACTION), rng)):
        m = mo.generate(action, frames, fps=25.0, seed=clip_seed)
        view, side = 1 + i % 8, 1 + (i // 8) % 2
        # orig_cam (sx, sy, tx, ty): a weak-perspective camera around the subject.
        orig_cam = np.tile([0.9, 0.9, 0.0, 0.1], (frames, 1)) + rng.normal(scale=0.005, size=(frames, 4))
        videos.append({"action": UESTC_ACTION[action], "view": view, "subject": 1 + i % 118, "side": side,
                       "pose": m.axis_angle[0].reshape(frames, 72), "joints3d": smpl_to_spin49(m.joints[0]),
                       "orig_cam": orig_cam})
    names = write_uestc_actor(root / "uestc", sorted_by_name(videos))
    return {"folder": str(root / "uestc"), "videos": len(names)}


def synthesize(out: Path, sources: list[str], n_clips: int, seed: int, quirks: bool = False) -> dict[str, Any]:
    """Write every requested source under ``out`` (plus the sources they annotate, see
    :data:`NEEDS`); returns what was written, per source."""
    unknown = [s for s in sources if s not in SOURCES + EXTRA_SOURCES]
    if unknown:
        raise ValueError(f"unknown source(s) {', '.join(unknown)} (choose from {', '.join(SOURCES + EXTRA_SOURCES)})")
    wanted = set(sources)
    for source in sources:
        wanted.update(NEEDS.get(source, ()))
    written: dict[str, Any] = {}
    for k, source in enumerate(SOURCES):
        if source not in wanted:
            continue
        source_seed = seed * 1000 + k
        if source == "humanact12":
            written[source] = synth_humanact12(out, n_clips, source_seed)
        elif source == "uestc":
            written[source] = synth_uestc(out, n_clips, source_seed)
        elif source == "ntu":
            from stages.synth.ntu_dataset import synth_ntu

            written[source] = synth_ntu(out, n_clips, source_seed, quirks=quirks)
        elif source == "amass":
            from stages.synth.amass_writer import synth_amass

            written[source] = synth_amass(out, n_clips, source_seed)
        elif source == "babel":
            from stages.synth.babel_writer import synth_babel

            written[source] = synth_babel(out, _smplh_clips(written), source_seed)
        elif source == "humanml3d":
            from stages.synth.humanml3d_writer import synth_humanml3d

            written[source] = synth_humanml3d(out, _smplh_clips(written), written["humanact12"]["names"], source_seed)
        else:
            from stages.synth.h36m_writer import synth_h36m

            written[source] = synth_h36m(out, n_clips, source_seed)
    if "xpose" in wanted:
        from stages.synth.xpose_dataset import synth_xpose

        written["xpose"] = synth_xpose(out / "xpose", n_clips, seed * 1000 + len(SOURCES), quirks=quirks)
    return written


def _smplh_clips(written: dict[str, Any]) -> list[dict[str, Any]]:
    """The SMPL+H G AMASS clips (BABEL and HumanML3D refer to those, never to SMPL-X G files)."""
    return [c for c in written["amass"]["clips"] if c["layout"] == "smplh"]
