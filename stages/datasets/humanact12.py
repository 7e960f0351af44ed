"""HumanAct12: the raw Action2Motion ``.npy`` folder (one clip per file) and ACTOR's
``humanact12poses.pkl`` (one clip per entry), plus the raw clips on another skeleton."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA, ClipRecord
from stages.datasets import Dataset, Reader, Synth, read_entry, release_id


@stage(name="humanact12_clip", version="1", inputs={"raw": Input("humanact12")}, output=CLIP_SCHEMA)
def humanact12_clip(raw: SourceFile) -> dict:
    """One raw HumanAct12 (Action2Motion) ``.npy`` file."""
    from stages.readers.humanact12 import read_raw_file

    return read_raw_file(raw.path, rel=raw.rel, digest=raw.digest).validate().to_record()


@stage(name="humanact12_actor_clips", version="2",
       inputs={"pickle": Input("humanact12_actor"), "model": Input("body_model", broadcast=True)},
       output=CLIP_SCHEMA, expand=True)
def humanact12_actor_clips(pickle: SourceFile, model: dict) -> dict:
    """ACTOR's ``humanact12poses.pkl``: one clip per entry (restricted unpickler). With an SMPL
    model configured, joints come from the model and the entry's ``poses``; else from ``joints3D``."""
    from stages.readers.humanact12 import HumanAct12Poses

    poses = HumanAct12Poses(pickle.path, rel=pickle.rel, digest=pickle.digest)
    records = list(poses)
    if model.get("path"):
        records = [_joints_from_model(rec, model) for rec in records]
    return {rec.clip_id: rec.validate().to_record() for rec in records}


def _joints_from_model(record, model: dict):
    """Replace a clip's joints by the SMPL model's joints for its axis-angle poses."""
    import numpy as np

    from stages.body.models import BodyModelConfig, joints_from_pose, load_body_model

    if model["model_type"] != "smpl":
        raise ValueError(f"HumanAct12 poses are SMPL (72 values): set [params.body_model] model_type = "
                         f"\"smpl\", not {model['model_type']!r}")
    loaded = load_body_model(BodyModelConfig("smpl", model["path"], model["gender"], model["num_betas"]))
    axis_angle = record.channels["axis_angle"][0].reshape(record.frames, 72).astype(np.float64)
    joints = joints_from_pose(loaded, axis_angle[:, :3], axis_angle[:, 3:])
    record.joints = joints[None].astype(np.float32)
    notes = record.provenance.get("notes") or []
    notes = notes if isinstance(notes, list) else [notes]
    record.provenance = {**record.provenance, "notes": notes + [
        f"joints from the SMPL model {model['rel']} (sha256 {model['digest'][:16]}), not the file's joints3D"]}
    return record


@dataclass(frozen=True)
class MapParams:
    target: str = "t2m22"


@stage(name="humanact12_mapped", version="1", inputs={"clip": Input("humanact12_clip")}, params=MapParams,
       output=CLIP_SCHEMA)
def humanact12_mapped(clip: dict, params: MapParams) -> dict:
    """HumanAct12 (SMPL-24) clips on another skeleton (default the HumanML3D t2m-22)."""
    from stages.body.mapping import map_clip

    return map_clip(ClipRecord.from_record(clip), params.target).validate().to_record()


def read_raw(path: Path, index: int | None) -> Any:
    from stages.readers.humanact12 import read_raw_file

    return read_raw_file(path)


def read_pickle(path: Path, index: int | None) -> Any:
    from stages.readers.humanact12 import HumanAct12Poses

    return read_entry(HumanAct12Poses(path), path, index)


DATASET = Dataset(
    name="humanact12", title="HumanAct12",
    sources=(Source("humanact12", pattern="*.npy", optional=True),
             Source("humanact12_actor", pattern="humanact12poses.pkl", clip_id=release_id, optional=True)),
    stages=(humanact12_clip, humanact12_actor_clips, humanact12_mapped),
    readers=(Reader("humanact12", read_raw, guess=lambda p: p.suffix == ".npy"),
             Reader("humanact12-pkl", read_pickle,
                    guess=lambda p: p.suffix == ".pkl" and "humanact12" in p.name.lower())),
    synth=Synth(write="stages.synth.datasets:write_humanact12", seed_slot=0,
                release="stages.synth.datasets:release_humanact12"),
    example_paths={"humanact12": "raw/humanact12", "humanact12_actor": "raw/HumanAct12Poses"},
    docs=("docs/sources.md", "HumanAct12"),
)
