"""``motionpipe synth``: whole synthetic raw datasets in each source's exact native format.

The ``write_*`` and ``release_*`` functions are the writers the dataset modules name
(``stages/datasets/*.py``, ``Synth``), all with one signature:
``write_x(out, n_clips, seed, *, quirks, written)`` and ``release_x(out, scale, seed, *, options)``
(``written``: what the writers before returned; ``options``: ``ntu60`` and the ``sources`` asked for).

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
from stages.synth.action_labels import HUMANACT12_FINE, UESTC_ACTION
from stages.synth.spin49 import smpl_to_spin49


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


def write_humanact12(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    return synth_humanact12(out, n_clips, seed)


def write_uestc(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    return synth_uestc(out, n_clips, seed)


def write_ntu(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    from stages.synth.ntu_dataset import synth_ntu

    return synth_ntu(out, n_clips, seed, quirks=quirks)


def write_amass(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    from stages.synth.amass_writer import synth_amass

    return synth_amass(out, n_clips, seed)


def write_babel(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    from stages.synth.babel_writer import synth_babel

    return synth_babel(out, _smplh_clips(written), seed)


def write_humanml3d(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    from stages.synth.humanml3d_writer import synth_humanml3d

    return synth_humanml3d(out, _smplh_clips(written), written["humanact12"]["names"], seed)


def write_h36m(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    from stages.synth.h36m_writer import synth_h36m

    return synth_h36m(out, n_clips, seed)


def write_xpose(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict[str, Any]:
    """The Xpose set (ExPose outputs, Kinect files, HumanAct12 clips, videos) in its own folder."""
    from stages.synth.xpose_dataset import synth_xpose

    return synth_xpose(out / "xpose", n_clips, seed, quirks=quirks)


def release_ntu(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    from stages.synth.ntu_release import synth_ntu_release

    return synth_ntu_release(out, scale, seed, release="ntu60" if options.get("ntu60") else "ntu120")


def release_humanact12(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    from stages.synth.humanact12_release import synth_humanact12_release

    return synth_humanact12_release(out, scale, seed)


def release_uestc(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    from stages.synth.uestc_release import synth_uestc_release

    return synth_uestc_release(out, scale, seed)


def release_h36m(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    from stages.synth.h36m_writer import synth_h36m_release

    return synth_h36m_release(out, scale, seed)


def release_amass(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    """AMASS with its BABEL JSONs and HumanML3D index; the index also lists the HumanAct12 clips
    written just before, when they were asked for."""
    from stages.synth.amass_release import synth_amass_release

    names = sorted(p.name for p in (out / "humanact12").glob("*.npy")) \
        if "humanact12" in options.get("sources", ()) else []
    return synth_amass_release(out, scale, seed, humanact12_names=names)


def release_expose(out: Path, scale: float, seed: int, *, options: dict) -> dict[str, Any]:
    from stages.synth.xpose_release import synth_expose_release

    return synth_expose_release(out, scale, seed)


def _smplh_clips(written: dict[str, Any]) -> list[dict[str, Any]]:
    """The SMPL+H G AMASS clips (BABEL and HumanML3D refer to those, never to SMPL-X G files)."""
    return [c for c in written["amass"]["clips"] if c["layout"] == "smplh"]
