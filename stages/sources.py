"""Source stages: raw dataset files -> canonical clip records (``schemas.clip``).

Each wraps a reader from ``stages/readers``; the engine hands it the raw file (path, relative path
and content digest) and stores the record. Multi-clip files (ACTOR pickles, the UESTC release)
are expand stages: one input file, one output clip per entry, each under its own clip id.
"""

from __future__ import annotations

from pipeline import Input, stage
from pipeline.sources import SourceFile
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


@stage(name="humanact12_actor_clips", version="1", inputs={"pickle": Input("humanact12_actor")},
       output=CLIP_SCHEMA, expand=True)
def humanact12_actor_clips(pickle: SourceFile) -> dict:
    """ACTOR's ``humanact12poses.pkl``: one clip per entry (restricted unpickler)."""
    from stages.readers.humanact12 import HumanAct12Poses

    poses = HumanAct12Poses(pickle.path, rel=pickle.rel, digest=pickle.digest)
    return {rec.clip_id: rec.validate().to_record() for rec in poses}


@stage(name="uestc_clips", version="1",
       inputs={"pickle": Input("uestc"), "names": Input("uestc_names"), "frames": Input("uestc_frames"),
               "classes": Input("uestc_classes")},
       output=CLIP_SCHEMA, expand=True)
def uestc_clips(pickle: SourceFile, names: SourceFile, frames: SourceFile, classes: SourceFile) -> dict:
    """The ACTOR UESTC release (pickle + info/*.txt, all four in the key): one clip per kept video."""
    import os

    from stages.readers.uestc import UESTCReader

    reader = UESTCReader(os.path.dirname(pickle.path), digest=pickle.digest)
    return {rec.clip_id: rec.validate().to_record() for rec in reader}
