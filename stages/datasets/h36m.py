"""Human3.6M: the motion-prediction exp-map text files (and their 17- and 22-joint subsets), the
official D3_Positions ``.cdf`` files and VideoPose3D's ``data_3d_h36m.npz``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA, ClipRecord
from stages.datasets import Dataset, Reader, Synth, read_entry, release_id


def expmap_clip_id(rel: str) -> str:
    """``S1/walking_1.txt`` -> ``S1_walking_1`` (the reader's clip id)."""
    from stages.readers.h36m import parse_clip_name

    meta = parse_clip_name(rel)
    return f"{meta['subject']}_{meta['action']}_{meta['subaction']}"


def d3_clip_id(rel: str) -> str:
    """``S1/MyPoseFeatures/D3_Positions/Eating 2.cdf`` -> ``S1_eating_1`` (metadata.xml takes)."""
    from stages.readers.h36m_positions import parse_d3_name

    meta = parse_d3_name(rel)
    return f"{meta['subject']}_{meta['action']}_{meta['subaction']}"


@dataclass(frozen=True)
class ExpmapParams:
    fk: Literal["correct", "martinez"] = "correct"


@stage(name="h36m_expmap_clip", version="1", inputs={"raw": Input("h36m_expmap")}, params=ExpmapParams,
       output=CLIP_SCHEMA)
def h36m_expmap_clip(raw: SourceFile, params: ExpmapParams) -> dict:
    """One motion-prediction exp-map file (50 Hz, 32 joints; correct or Martinez FK)."""
    from stages.readers.h36m import read_h36m_expmap

    return read_h36m_expmap(raw.path, root=raw.root, fk=params.fk).validate().to_record()


@stage(name="h36m_d3_clip", version="1", inputs={"raw": Input("h36m_d3")}, output=CLIP_SCHEMA)
def h36m_d3_clip(raw: SourceFile) -> dict:
    """One official D3_Positions ``.cdf`` (world z-up, mm -> m)."""
    from stages.readers.h36m_positions import read_d3_positions

    return read_d3_positions(raw.path, root=raw.root).validate().to_record()


@stage(name="h36m_videopose3d_clips", version="1", inputs={"npz": Input("h36m_videopose3d")},
       output=CLIP_SCHEMA, expand=True)
def h36m_videopose3d_clips(npz: SourceFile) -> dict:
    """VideoPose3D's ``data_3d_h36m.npz`` (restricted unpickler): one clip per subject and action."""
    from stages.readers.h36m_positions import VideoPose3DPositions

    clips = VideoPose3DPositions(npz.path, root=npz.root)
    return {rec.clip_id: rec.validate().to_record() for rec in clips}


@stage(name="h36m17", version="1", inputs={"clip": Input("h36m_expmap_clip")}, output=CLIP_SCHEMA)
def h36m17(clip: dict) -> dict:
    """Human3.6M exp-map clips on the common 17-joint subset (VideoPose3D order)."""
    from stages.body.mapping import map_clip

    return map_clip(ClipRecord.from_record(clip), "h36m17").validate().to_record()


@stage(name="h36m_ltd22", version="1", inputs={"clip": Input("h36m_expmap_clip")}, output=CLIP_SCHEMA)
def h36m_ltd22(clip: dict) -> dict:
    """Human3.6M exp-map clips on LTD's 22 joints (the 3D motion-prediction protocol)."""
    from stages.body.mapping import map_clip

    return map_clip(ClipRecord.from_record(clip), "h36m_ltd22").validate().to_record()


def read_expmap(path: Path, index: int | None, fk: str = "correct") -> Any:
    from stages.readers.h36m import read_h36m_expmap

    return read_h36m_expmap(path, fk=fk)


def read_d3(path: Path, index: int | None) -> Any:
    from stages.readers.h36m_positions import read_d3_positions

    return read_d3_positions(path)


def read_videopose3d(path: Path, index: int | None) -> Any:
    from stages.readers.h36m_positions import VideoPose3DPositions

    return read_entry(VideoPose3DPositions(path), path, index)


DATASET = Dataset(
    name="h36m", title="Human3.6M",
    sources=(Source("h36m_expmap", pattern="S*/*_*.txt", clip_id=expmap_clip_id, optional=True),
             Source("h36m_d3", pattern="S*/MyPoseFeatures/D3_Positions/{*.cdf,*.cdf.mat}", clip_id=d3_clip_id,
                    optional=True),
             Source("h36m_videopose3d", pattern="data_3d_h36m.npz", clip_id=release_id, optional=True)),
    stages=(h36m_expmap_clip, h36m_d3_clip, h36m_videopose3d_clips, h36m17, h36m_ltd22),
    readers=(Reader("h36m-expmap", read_expmap, guess=lambda p: p.suffix == ".txt" and p.parent.name.startswith("S"),
                    options=("fk",)),
             Reader("h36m-d3", read_d3, guess=lambda p: p.suffix == ".cdf" or p.name.endswith(".cdf.mat")),
             Reader("videopose3d", read_videopose3d, guess=lambda p: p.name == "data_3d_h36m.npz")),
    synth=Synth(write="stages.synth.datasets:write_h36m", seed_slot=6, release="stages.synth.datasets:release_h36m"),
    example_paths={"h36m_expmap": "raw/h36m/dataset", "h36m_d3": "raw/h36m", "h36m_videopose3d": "raw/h36m"},
    docs=("docs/sources.md", "Human3.6M"),
)
