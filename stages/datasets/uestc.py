"""UESTC in ACTOR's layout: ``vibe_cache_refined.pkl`` and its ``info/*.txt`` files -> one canonical
clip per kept video."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA
from stages.datasets import Dataset, Reader, Synth, read_entry, release_id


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
    roots = {f.root for f in files}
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


def read_release(path: Path, index: int | None) -> Any:
    from stages.readers.uestc import UESTCReader

    return read_entry(UESTCReader(path.parent if path.is_file() else path), path, index)


DATASET = Dataset(
    name="uestc", title="UESTC (ACTOR layout)",
    sources=(Source("uestc", pattern="vibe_cache_refined.pkl", clip_id=release_id, optional=True),
             Source("uestc_names", pattern="info/names.txt", clip_id=release_id, optional=True),
             Source("uestc_frames", pattern="info/num_frames_min.txt", clip_id=release_id, optional=True),
             Source("uestc_classes", pattern="info/action_classes.txt", clip_id=release_id, optional=True)),
    stages=(uestc_clips,),
    readers=(Reader("uestc", read_release, guess=lambda p: p.is_dir() or p.name == "vibe_cache_refined.pkl"),),
    synth=Synth(write="stages.synth.datasets:write_uestc", seed_slot=1, release="stages.synth.datasets:release_uestc"),
    example_paths={"uestc": "raw/uestc", "uestc_names": "raw/uestc", "uestc_frames": "raw/uestc",
                   "uestc_classes": "raw/uestc"},
    docs=("docs/sources.md", "UESTC (ACTOR layout)"),
)
