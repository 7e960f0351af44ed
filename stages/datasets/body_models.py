"""Body models (SMPL, SMPL-H, SMPL-X) the user brings: a supplementary source, chosen by type and
gender by the stages that need one (``body_model`` here, the Xpose DAGs' SMPL-X ``xpose_body_model``
and AMASS's ``amass_body_models``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pipeline import Input, Source, family
from schemas.body_models import BODY_MODEL
from stages.datasets import Dataset


@dataclass(frozen=True)
class BodyModelParams:
    model_type: Literal["smpl", "smplh", "smplx"] = "smpl"
    gender: Literal["neutral", "male", "female"] = "neutral"
    num_betas: int = 10


@family(version="1", inputs={"files": Input("body_models")}, params=BodyModelParams, output=BODY_MODEL,
        granularity="global")
def body_model_choice(files, params: BodyModelParams) -> dict:
    """The ``<TYPE>_<GENDER>`` body-model file in ``[sources.body_models]`` (checked by loading
    it), else its one file with another name, else none (models of other types are ignored). Its
    content digest is in this stage's key, so replacing the file reruns its consumers."""
    from stages.body.models import BodyModelConfig, load_body_model, model_file_kind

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


body_model = body_model_choice.instance("body_model")

DATASET = Dataset(
    name="body_models", title="Body models (SMPL, SMPL-H, SMPL-X)",
    sources=(Source("body_models", pattern="*", optional=True, supplementary=True),),
    stages=(body_model,),
    docs=("docs/sources.md", "Body models (SMPL, SMPL-H, SMPL-X)"),
    record=BODY_MODEL,
)
