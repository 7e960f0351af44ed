"""A toy dataset, "MoCap text": one ``<name>.mocap`` file per clip, a header line ``fps F`` then one
line of 22 x 3 joint positions (metres, y up) per frame. tests/test_add_a_dataset.py copies this
module into ``stages/datasets/`` of a copy of the project and adds one line to a DAG."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA
from stages.datasets import Dataset, Reader, Synth


def read_mocap(path: str, rel: str | None = None) -> Any:
    """One ``.mocap`` file -> a ClipRecord on the t2m-22 skeleton."""
    import numpy as np

    from schemas.clip import ClipRecord

    lines = Path(path).read_text().splitlines()
    fps = float(lines[0].split()[1])
    joints = np.array([[float(v) for v in line.split()] for line in lines[1:]], np.float32).reshape(1, -1, 22, 3)
    name = Path(rel or path).name
    return ClipRecord(clip_id=name[: -len(".mocap")], source="mocap", fps=fps, skeleton="t2m22", joints=joints,
                      valid=np.ones(joints.shape[:2], bool), provenance={"path": rel or path})


@stage(name="mocap_clip", version="1", inputs={"raw": Input("mocap")}, output=CLIP_SCHEMA)
def mocap_clip(raw: SourceFile) -> dict:
    """One ``.mocap`` file."""
    return read_mocap(raw.path, raw.rel).validate().to_record()


def write_mocap(out: Path, n_clips: int, seed: int, *, quirks: bool, written: dict) -> dict:
    """``n_clips`` files of a few frames of seeded noise around a standing pose."""
    import numpy as np

    rng = np.random.default_rng(seed)
    folder = out / "mocap"
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n_clips):
        frames = rng.normal(0.0, 0.01, size=(5 + i, 66)) + np.linspace(0.0, 1.7, 66)
        body = "\n".join(" ".join(f"{v:.5f}" for v in row) for row in frames)
        (folder / f"clip{i:03d}.mocap").write_text(f"fps 30\n{body}\n")
    return {"folder": str(folder), "files": n_clips}


DATASET = Dataset(
    name="mocap", title="MoCap text (a toy dataset)",
    sources=(Source("mocap", pattern="*.mocap", optional=True),),
    stages=(mocap_clip,),
    readers=(Reader("mocap", lambda path, index: read_mocap(str(path)), guess=lambda p: p.suffix == ".mocap"),),
    synth=Synth(write="stages.datasets.mocap:write_mocap", seed_slot=99),
    example_paths={"mocap": "raw/mocap"},
    docs=("docs/sources.md", "NTU RGB+D 60 / 120"),  # a toy: it borrows a section
)
