"""The demo DAG's stages: load toy joint clips, mirror, centre, normalise, pack.

They exercise every shape the engine supports (map, expand, reduce, broadcast, group) on
data ``write_demo_clips`` generates; the real dataset stages replace them in later DAGs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline import Input, stage
from pipeline.source_files import SourceFile
from schemas.demo import JOINTS, PACK, STATS


def write_demo_clips(folder: str, n_clips: int = 24, seed: int = 0, joints: int = 22) -> list[str]:
    """Write ``n_clips`` toy (T, J, 3) float32 clips as ``clip_NNNN.npy``; returns their names."""
    import os

    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    names = []
    for i in range(n_clips):
        frames = int(rng.integers(40, 120))
        t = np.arange(frames, dtype=np.float64)[:, None] / 20.0
        phase = rng.uniform(0, 2 * np.pi, size=(1, joints))
        base = rng.normal(scale=0.3, size=(joints, 3))
        motion = base[None] + 0.1 * np.stack([np.sin(2 * np.pi * t + phase), np.cos(np.pi * t + phase),
                                               0.2 * t + 0 * phase], axis=-1)
        name = f"clip_{i:04d}.npy"
        np.save(os.path.join(folder, name), motion.astype(np.float32), allow_pickle=False)
        names.append(name)
    return names


@stage(name="load_clip", version="1", inputs={"raw": Input("demo_raw")}, output=JOINTS)
def load_clip(raw: SourceFile) -> np.ndarray:
    """Read one clip file; refuse anything but finite float32 (T, J, 3)."""
    joints = np.load(raw.path, allow_pickle=False)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise ValueError(f"{raw.rel}: expected a (T, J, 3) array, got shape {joints.shape}")
    if not np.isfinite(joints).all():
        raise ValueError(f"{raw.rel}: contains NaN or infinite values")
    return joints.astype(np.float32)


@stage(name="mirror", version="1", inputs={"joints": Input("load_clip")}, output=JOINTS, expand=True)
def mirror(joints: np.ndarray, clip_id: str) -> dict[str, np.ndarray]:
    """A clip and its x-mirrored copy ``M<clip>`` (1 -> 2)."""
    flipped = joints.copy()
    flipped[..., 0] *= -1
    return {clip_id: joints, f"M{clip_id}": flipped}


@dataclass(frozen=True)
class CenterParams:
    root_joint: int = 0


@stage(name="center", version="1", inputs={"joints": Input("mirror")}, params=CenterParams, output=JOINTS)
def center(joints: np.ndarray, params: CenterParams) -> np.ndarray:
    """Move the root joint's ground position at frame 0 to the origin."""
    offset = joints[0, params.root_joint].copy()
    offset[1] = 0.0
    return (joints - offset).astype(np.float32)


@dataclass(frozen=True)
class StatsParams:
    eps: float = 1e-6


@stage(name="stats", version="1", inputs={"clips": Input("center")}, params=StatsParams, output=STATS,
       granularity="global")
def stats(clips, params: StatsParams) -> dict:
    """Per-joint mean and std over every frame of every clip, float64 in sorted clip order."""
    total = None
    sq = None
    frames = 0
    for clip in clips:  # sorted by clip id
        x = clips[clip].astype(np.float64)
        total = x.sum(axis=0) if total is None else total + x.sum(axis=0)
        sq = (x * x).sum(axis=0) if sq is None else sq + (x * x).sum(axis=0)
        frames += x.shape[0]
    mean = total / frames
    std = np.sqrt(np.maximum(sq / frames - mean * mean, 0.0)) + params.eps
    return {"mean": mean.astype(np.float32), "std": std.astype(np.float32), "frames": frames, "clips": len(clips)}


@stage(name="normalize", version="1", inputs={"joints": Input("center"), "stats": Input("stats", broadcast=True)},
       output=JOINTS)
def normalize(joints: np.ndarray, stats: dict) -> np.ndarray:
    """(x - mean) / std with the dataset statistics (a broadcast input)."""
    return ((joints - stats["mean"]) / stats["std"]).astype(np.float32)


@dataclass(frozen=True)
class PackParams:
    clips_per_group: int = 8


def pack_groups(clip_ids: list[str], params: PackParams) -> dict[str, list[str]]:
    """Consecutive runs of ``clips_per_group`` sorted clip ids."""
    n = params.clips_per_group
    return {f"pack-{i // n:05d}": clip_ids[i:i + n] for i in range(0, len(clip_ids), n)}


@stage(name="pack", version="1", inputs={"clips": Input("normalize")}, params=PackParams, output=PACK,
       granularity="group", group_by=pack_groups)
def pack(clips, params: PackParams) -> dict:
    """Concatenate a group's clips along time, with their ids and lengths (N -> M)."""
    arrays = [clips[c] for c in clips]
    return {"joints": np.concatenate(arrays, axis=0), "clips": list(clips), "lengths": [int(a.shape[0]) for a in arrays]}
