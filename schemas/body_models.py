"""Schemas of the body-model stages (``stages.datasets.amass``, ``stages.datasets.body_models``).

``body_model_files``: ``{model_type: {gender: {path, rel, digest}}}`` of the SMPL+H / SMPL-X files
found (``amass_body_models``); ``body_model_choice``: the one chosen file (``path`` None if none),
with its type, gender and ``num_betas`` (``body_model``, ``xpose_body_model``).
"""

from pipeline.schema import Json, Schema

BODY_MODELS = Schema(name="body_model_files", version="1", body=Json())
BODY_MODEL = Schema(name="body_model_choice", version="1", body=Json())
