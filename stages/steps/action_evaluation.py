"""Evaluation stages of the ``train_umcvae`` / ``train_dsag`` DAGs: ``eval_<model>_<dataset>`` runs
the action-conditioned protocol (``stages/evaluation/action_protocol.py``) on a training stage's
checkpoint, the view's recognizer stage and the view's shards; the output is an ``eval_metrics``
record (the metrics JSON + the length plot PNG).

``[params.eval_*]``: the fields of :class:`ActionEvalParams`. ``seeds`` left unset is 20 (ACTOR) for
a ``paper``-preset model and 3 for a ``tiny`` one (demos, tests); set it to fix the count. A model
or recognizer stage that trained nothing (its record is a ``meta.skipped`` placeholder) gives a
notice and a record saying why, not a failure.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import Input, family, notice
from schemas.evaluation import EVAL_METRICS
from stages.evaluation.action_protocol import ProtocolParams


@dataclass(frozen=True)
class ActionEvalParams(ProtocolParams):
    """The protocol settings (:class:`ProtocolParams`) as ``[params.eval_*]``."""


def to_json(value: Any) -> Any:
    """A metrics value as plain JSON (numpy scalars/arrays to Python, non-finite floats to None,
    keys as strings)."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    return value if isinstance(value, str) or value is None else str(value)


def model_info(record: dict, **where: Any) -> dict[str, Any]:
    """The ``model`` part of the metrics JSON for a training stage's checkpoint record."""
    meta = record["meta"]
    return {"kind": meta.get("kind"), "preset": meta.get("preset"), "step": meta.get("step"),
            "config": meta.get("config"), "train_params": meta.get("params"),
            "digest": hashlib.sha256(np.asarray(record["weights"], np.uint8).tobytes()).hexdigest(), **where}


def skipped_output(reason: str, **what: Any) -> dict:
    """The record of an evaluation that did not run (and the notice saying why)."""
    notice(reason)
    return {"metrics": to_json({"skipped": reason, **what}), "length_plot_png": np.zeros(0, np.uint8)}


@family(version="1", params=ActionEvalParams, output=EVAL_METRICS, granularity="global")
def evaluate_stage(model: Any, recognizer: Any, shards: Any, shard_set: dict, params: ActionEvalParams, *,
                   model_stage: str, recognizer_stage: str) -> dict:
    """An ``eval_*`` stage (global; inputs as the engine passes them, {"*": record}), naming its
    model and recognizer stages in the metrics (the bindings)."""
    from stages.evaluation.action_protocol import EvaluationError, TooFewClips, evaluate_record
    from stages.evaluation.lengths import length_plot_png
    from stages.training.records import materialise

    m, r = model["*"], recognizer["*"]
    view = shard_set["*"]["manifest"]["dataset"]["view"]
    for what, rec, name in (("model", m, model_stage), ("recognizer", r, recognizer_stage)):
        if rec["meta"].get("skipped"):
            return skipped_output(f"{what} stage {name!r} trained nothing ({rec['meta']['skipped']}); "
                                  f"nothing evaluated", model={"stage": model_stage},
                                  evaluator={"stage": recognizer_stage}, dataset={"view": view})
    with tempfile.TemporaryDirectory(prefix="eval_") as tmp:
        folder = materialise(shards, shard_set["*"], Path(tmp) / "shards")
        try:
            out = evaluate_record(m, r, folder, params)
        except TooFewClips as exc:
            return skipped_output(f"{model_stage} on {view}: {exc}; nothing evaluated", model={"stage": model_stage},
                                  evaluator={"stage": recognizer_stage}, dataset={"view": view})
        except EvaluationError as exc:
            raise EvaluationError(f"{model_stage} on {view}: {exc}") from None
    out["model"] = model_info(m, stage=model_stage)
    out["evaluator"]["stage"] = recognizer_stage
    out["dataset"]["source"] = {"stage": f"{view}_shards"}
    png = length_plot_png(out["length_analysis"], f"{model_stage} on {view}: mean length per class")
    return {"metrics": to_json(out), "length_plot_png": np.frombuffer(png, np.uint8).copy()}


def view_ports(view: str) -> dict[str, Input]:
    """A view's ``shards`` and ``shard_set`` ports (the shards port first: a global stage's first
    port lists the clips it reads)."""
    return {"shards": Input(f"{view}_shards"), "shard_set": Input(f"{view}_shard_set")}


def action_eval(name: str, model_stage: str, recognizer_stage: str, view: str):
    """The ``eval_*`` stage ``name``: an instance of :func:`evaluate_stage`."""
    return evaluate_stage.instance(name, inputs={**view_ports(view), "model": Input(model_stage),
                                                 "recognizer": Input(recognizer_stage)},
                                   model_stage=model_stage, recognizer_stage=recognizer_stage)


def recognizer(name: str, view: str):
    """The recognizer-training stage ``name`` on a view's shards (``recognizer_training``)."""
    from stages.steps.recognizers import train_recognizer_stage

    return train_recognizer_stage.instance(name, inputs=view_ports(view))
