"""AMASS: SMPL+H G / SMPL-X G motion ``.npz`` files -> canonical clip records.

* ``amass_body_models`` (global): the SMPL+H / SMPL-X model files in ``[sources.body_models]``,
  by type and gender.
* ``amass_clips`` (expand, one child per motion file, none for a subject ``shape.npz``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline import Input, Source, SourceFile, notice, stage
from schemas.body_models import BODY_MODELS
from schemas.clip import CLIP_SCHEMA
from stages.datasets import Dataset, Reader, Synth

AMASS_NUM_BETAS = 10  # shape coefficients the SMPL+H / SMPL-X models take (smplx: 10 for AMASS's 16-beta files)


@stage(name="amass_body_models", version="1", inputs={"files": Input("body_models")}, output=BODY_MODELS,
       granularity="global")
def amass_body_models(files) -> dict:
    """``{model_type: {gender: {path, rel, digest}}}`` of the SMPL+H and SMPL-X files found.
    Their digests are in this output, so replacing a model file reruns the clips that use it."""
    from stages.body.models import model_file_kind

    found: dict[str, dict[str, dict]] = {}
    for clip in files:
        f = files[clip]
        kind = model_file_kind(f.rel)
        if kind is None:
            continue
        model_type, gender = kind
        if model_type not in ("smplh", "smplx"):
            continue
        if gender in found.get(model_type, {}):
            raise ValueError(f"body_models: two {model_type} {gender} model files: "
                             f"{found[model_type][gender]['rel']} and {f.rel}")
        found.setdefault(model_type, {})[gender] = {"path": f.path, "rel": f.rel, "digest": f.digest}
    return found


def _peek_layout(path: str) -> tuple[str, str]:
    """(model type, gender) of an AMASS file without reading its motion."""
    from stages.readers.amass import peek_amass

    return peek_amass(path)


@stage(name="amass_clips", version="1",
       inputs={"raw": Input("amass"), "models": Input("amass_body_models", broadcast=True)},
       output=CLIP_SCHEMA, expand=True)
def amass_clips(raw: SourceFile, models: dict, clip_id: str) -> dict:
    """One AMASS ``.npz`` (SMPL+H G or SMPL-X G). Joints from the file's own gender model when
    ``[sources.body_models]`` has one, else the default skeleton. Subject ``shape.npz`` files
    give no clip (a notice says so)."""
    from stages.readers.amass import NoMotionData, read_amass_npz
    from stages.readers.paths import PathEscapeError, inside_root

    if not inside_root(raw.path, raw.rel):
        raise PathEscapeError(f"{raw.rel}: resolves outside the AMASS source root (a symlink out?); refused")
    try:
        model_type, gender = _peek_layout(raw.path)
    except NoMotionData as exc:
        notice(str(exc))
        return {}
    from stages.body.models import model_for

    model, _ = model_for(models, model_type, gender, AMASS_NUM_BETAS)
    record = read_amass_npz(raw.path, rel=raw.rel, digest=raw.digest, body_model=model)
    return {clip_id: record.validate().to_record()}


def read_file(path: Path, index: int | None) -> Any:
    from stages.readers.amass import read_amass_npz

    return read_amass_npz(path)


DATASET = Dataset(
    name="amass", title="AMASS (SMPL+H G and SMPL-X G)",
    sources=(Source("amass", pattern="*.npz", optional=True),),
    stages=(amass_body_models, amass_clips),
    readers=(Reader("amass", read_file, guess=lambda p: p.suffix == ".npz", catch_all=True),),
    synth=Synth(write="stages.synth.datasets:write_amass", seed_slot=3, release="stages.synth.datasets:release_amass"),
    example_paths={"amass": "raw/amass"},
    docs=("docs/sources.md", "AMASS"),
)
