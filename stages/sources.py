"""Source stages: raw dataset files -> canonical clip records (``schemas.clip``).

Each wraps a reader from ``stages/readers``; the engine hands it the raw file (path, relative path
and content digest) and stores the record. Multi-clip files (ACTOR pickles, the UESTC release)
are expand stages: one input file, one output clip per entry, each under its own clip id.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pipeline import Input, stage
from pipeline.sources import SourceFile
from schemas.body_models import BODY_MODEL
from schemas.clip import CLIP_SCHEMA

RELEASE = "release"  # the one clip id of single-file releases (their files join on it)


def release_id(rel_path: str) -> str:
    """Clip id of every file of a one-release source (a pickle plus its index files)."""
    return RELEASE


@stage(name="ntu_clip", version="1", inputs={"raw": Input("ntu")}, output=CLIP_SCHEMA)
def ntu_clip(raw: SourceFile) -> dict:
    """One NTU RGB+D ``.skeleton`` file."""
    from stages.readers.ntu import read_ntu_bytes

    return read_ntu_bytes(raw.read_bytes(), raw.path, rel=raw.rel).validate().to_record()


@stage(name="humanact12_clip", version="1", inputs={"raw": Input("humanact12")}, output=CLIP_SCHEMA)
def humanact12_clip(raw: SourceFile) -> dict:
    """One raw HumanAct12 (Action2Motion) ``.npy`` file."""
    from stages.readers.humanact12 import read_raw_file

    return read_raw_file(raw.path, rel=raw.rel, digest=raw.digest).validate().to_record()


@dataclass(frozen=True)
class BodyModelParams:
    model_type: Literal["smpl", "smplh", "smplx"] = "smpl"
    gender: Literal["neutral", "male", "female"] = "neutral"
    num_betas: int = 10


@stage(name="body_model", version="1", inputs={"files": Input("body_models")}, params=BodyModelParams,
       output=BODY_MODEL, granularity="global")
def body_model(files, params: BodyModelParams) -> dict:
    """The ``<TYPE>_<GENDER>`` body-model file in ``[sources.body_models]`` (checked by loading
    it), else its one file with another name, else none (models of other types are ignored). Its content digest is in this stage's key, so replacing the file reruns its consumers."""
    from stages.body_models import BodyModelConfig, load_body_model, model_file_kind

    kinds = {c: model_file_kind(files[c].rel) for c in files}
    chosen = [c for c in files if kinds[c] == (params.model_type, params.gender)]
    if not chosen:  # a file under a name of the user's own: the only unrecognised one
        chosen = [c for c in files if kinds[c] is None and files[c].rel.lower().endswith((".pkl", ".npz"))]
    if not chosen:
        return {"path": None}
    if len(chosen) != 1:
        raise ValueError(f"body_models: {len(chosen)} files and none named "
                         f"{params.model_type.upper()}_{params.gender.upper()}.pkl/.npz: "
                         f"{', '.join(files[c].rel for c in chosen)}")
    f = files[chosen[0]]
    load_body_model(BodyModelConfig(params.model_type, f.path, params.gender, params.num_betas))
    return {"path": f.path, "rel": f.rel, "digest": f.digest, "model_type": params.model_type,
            "gender": params.gender, "num_betas": params.num_betas}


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

    from stages.body_models import BodyModelConfig, joints_from_pose, load_body_model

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


@stage(name="uestc_clips", version="1",
       inputs={"pickle": Input("uestc"), "names": Input("uestc_names"), "frames": Input("uestc_frames"),
               "classes": Input("uestc_classes")},
       output=CLIP_SCHEMA, expand=True)
def uestc_clips(pickle: SourceFile, names: SourceFile, frames: SourceFile, classes: SourceFile):
    """The ACTOR UESTC release (pickle + info/*.txt, all four in the key): one clip per kept video,
    yielded one at a time (the engine stores each before the next is made). The reader wants the
    release's folder: the four files' own when they sit in one (a local source), else a temporary
    folder of links to them (a remote source's verified copies live apart)."""
    import os
    import tempfile

    from stages.readers.uestc import UESTCReader

    files = (pickle, names, frames, classes)
    roots = {_source_root(f) for f in files}
    if len(roots) == 1:
        reader = UESTCReader(os.path.dirname(pickle.path), digest=pickle.digest)
        yield from ((rec.clip_id, rec.validate().to_record()) for rec in reader)
        return
    with tempfile.TemporaryDirectory(prefix="motionpipe-uestc-") as folder:
        for f in files:
            target = os.path.join(folder, *f.rel.split("/"))
            os.makedirs(os.path.dirname(target), exist_ok=True)
            os.symlink(os.path.abspath(f.path), target)
        reader = UESTCReader(os.path.dirname(os.path.join(folder, *pickle.rel.split("/"))), digest=pickle.digest)
        yield from ((rec.clip_id, rec.validate().to_record()) for rec in reader)


# -- Human3.6M --------------------------------------------------------------------------------

def h36m_expmap_clip_id(rel: str) -> str:
    """``S1/walking_1.txt`` -> ``S1_walking_1`` (the reader's clip id)."""
    from stages.readers.h36m import parse_clip_name

    meta = parse_clip_name(rel)
    return f"{meta['subject']}_{meta['action']}_{meta['subaction']}"


def h36m_d3_clip_id(rel: str) -> str:
    """``S1/MyPoseFeatures/D3_Positions/Eating 2.cdf`` -> ``S1_eating_1`` (metadata.xml takes)."""
    from stages.readers.h36m_positions import parse_d3_name

    meta = parse_d3_name(rel)
    return f"{meta['subject']}_{meta['action']}_{meta['subaction']}"


def _source_root(raw: SourceFile) -> str:
    return raw.path[: len(raw.path) - len(raw.rel)]


@dataclass(frozen=True)
class ExpmapParams:
    fk: Literal["correct", "martinez"] = "correct"


@stage(name="h36m_expmap_clip", version="1", inputs={"raw": Input("h36m_expmap")}, params=ExpmapParams,
       output=CLIP_SCHEMA)
def h36m_expmap_clip(raw: SourceFile, params: ExpmapParams) -> dict:
    """One motion-prediction exp-map file (50 Hz, 32 joints; correct or Martinez FK)."""
    from stages.readers.h36m import read_h36m_expmap

    return read_h36m_expmap(raw.path, root=_source_root(raw), fk=params.fk).validate().to_record()


@stage(name="h36m_d3_clip", version="1", inputs={"raw": Input("h36m_d3")}, output=CLIP_SCHEMA)
def h36m_d3_clip(raw: SourceFile) -> dict:
    """One official D3_Positions ``.cdf`` (world z-up, mm -> m)."""
    from stages.readers.h36m_positions import read_d3_positions

    return read_d3_positions(raw.path, root=_source_root(raw)).validate().to_record()


@stage(name="h36m_videopose3d_clips", version="1", inputs={"npz": Input("h36m_videopose3d")},
       output=CLIP_SCHEMA, expand=True)
def h36m_videopose3d_clips(npz: SourceFile) -> dict:
    """VideoPose3D's ``data_3d_h36m.npz`` (restricted unpickler): one clip per subject and action."""
    from stages.readers.h36m_positions import VideoPose3DPositions

    clips = VideoPose3DPositions(npz.path, root=_source_root(npz))
    return {rec.clip_id: rec.validate().to_record() for rec in clips}
