"""ExPose outputs on the NTU RGB+D and HumanAct12 frames (the Xpose DAGs' input): per-detection
``*_params.npz`` files (one folder per sample) or DSAG-style h5 chunks -> one ``expose_sample``
record per video.

* ``ntu_expose_npz`` / ``ha12_expose_npz`` (grouped by sample folder) and ``ntu_expose_h5``
  (expand) are instances of one family each; ``ntu_expose`` takes the npz sample, else the h5 one.
"""

from __future__ import annotations

from typing import Any

from pipeline import Input, Source, SourceFile, family, notice
from schemas.xpose import EXPOSE_SAMPLE
from stages.datasets import Dataset, Synth


def detection_id(rel: str) -> str:
    """``<sample>/<stem>_<k>/<stem>_<k>_params.npz`` -> ``<sample>/<stem>_<k>`` (one unit per file)."""
    return rel[: -len("_params.npz")] if rel.endswith("_params.npz") else rel


def by_sample(clip_ids: list[str], params: Any) -> dict[str, list[str]]:
    """Detections grouped by their sample folder (the first path component)."""
    groups: dict[str, list[str]] = {}
    for clip in clip_ids:
        groups.setdefault(clip.split("/", 1)[0], []).append(clip)
    return groups


@family(version="1", output=EXPOSE_SAMPLE, granularity="group", group_by=by_sample)
def _expose_samples(files, group_id: str) -> dict:
    from stages.readers.expose import group_detections, read_detection

    detections = [read_detection(files[c].path, rel=files[c].rel) for c in sorted(files)]
    sample = group_detections(detections)
    if sample.sample != group_id:
        raise ValueError(f"expose/{group_id}: detections name sample {sample.sample!r}, not the folder's {group_id!r}")
    for line in sample.notes:
        notice(line)
    return sample.to_record()


@family(version="1", output=EXPOSE_SAMPLE, expand=True)
def _expose_h5_samples(h5: SourceFile) -> dict:
    from stages.readers.expose import read_expose_h5

    return {name: s.to_record() for name, s in sorted(read_expose_h5(h5.path, rel=h5.rel).items())}


@family(version="1", output=EXPOSE_SAMPLE)
def _one_of(npz: dict | None, h5: dict | None) -> dict:
    if npz is not None and h5 is not None:
        notice("ExPose outputs both as npz files and in an h5 file; the npz files are used")
    return npz if npz is not None else h5


ntu_expose_npz = _expose_samples.instance("ntu_expose_npz", inputs={"files": Input("expose")})
ntu_expose_h5 = _expose_h5_samples.instance("ntu_expose_h5", inputs={"h5": Input("expose_h5")})
ntu_expose = _one_of.instance("ntu_expose", inputs={"npz": Input("ntu_expose_npz", optional=True),
                                                    "h5": Input("ntu_expose_h5", optional=True)})
ha12_expose_npz = _expose_samples.instance("ha12_expose_npz", inputs={"files": Input("expose_humanact12")})

DATASET = Dataset(
    name="expose", title="ExPose outputs (Xpose)",
    sources=(Source("expose", pattern="*_params.npz", clip_id=detection_id, optional=True),
             Source("expose_h5", pattern="*.h5", optional=True),
             Source("expose_humanact12", pattern="*_params.npz", clip_id=detection_id, optional=True)),
    stages=(ntu_expose_npz, ntu_expose_h5, ntu_expose, ha12_expose_npz),
    synth=Synth(write="stages.synth.datasets:write_xpose", seed_slot=7, extra=True,
                release="stages.synth.datasets:release_expose"),
    example_paths={"expose": "raw/xpose/expose", "expose_humanact12": "raw/xpose/expose_humanact12"},
    docs=("docs/xpose.md", "ExPose outputs as a source"),
    record=EXPOSE_SAMPLE,
)
