"""NTU RGB+D 60 / 120: one Kinect v2 ``.skeleton`` file per sample -> one canonical clip."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA
from stages.datasets import Dataset, Reader, Synth


@stage(name="ntu_clip", version="1", inputs={"raw": Input("ntu")}, output=CLIP_SCHEMA)
def ntu_clip(raw: SourceFile) -> dict:
    """One NTU RGB+D ``.skeleton`` file."""
    from stages.readers.ntu import read_ntu_bytes

    return read_ntu_bytes(raw.read_bytes(), raw.path, rel=raw.rel).validate().to_record()


def read_file(path: Path, index: int | None) -> Any:
    from stages.readers.ntu import read_ntu

    return read_ntu(path)


DATASET = Dataset(
    name="ntu", title="NTU RGB+D 60 / 120",
    sources=(Source("ntu", pattern="*.skeleton", optional=True),),
    stages=(ntu_clip,),
    readers=(Reader("ntu", read_file, guess=lambda p: p.suffix == ".skeleton"),),
    synth=Synth(write="stages.synth.datasets:write_ntu", seed_slot=2, release="stages.synth.datasets:release_ntu"),
    example_paths={"ntu": "raw/ntu"},
    docs=("docs/sources.md", "NTU RGB+D 60 / 120"),
)
