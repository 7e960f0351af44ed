"""Text-to-motion evaluation stages of the ``train_t2mgpt`` DAG (docs/evaluation.md).

* ``t2m_evaluator`` (global, on ``hml263_shards`` + ``hml263_shard_set``): trains our text–motion
  evaluator (:mod:`stages.evaluation.t2m_evaluator`) on the train split's caption/motion items,
  normalised with the view's ``t2m_mean``/``t2m_std``; ``[params.t2m_evaluator]``.
* ``eval_t2mgpt_vq``: the VQ-VAE reconstruction protocol; ``eval_t2mgpt``: the generation protocol
  (:mod:`stages.evaluation.t2m_protocol`) on the test split; ``[params.eval_t2mgpt_vq]``,
  ``[params.eval_t2mgpt]`` (the :class:`~stages.evaluation.t2m_protocol.ProtocolParams` fields:
  ``repeats`` = 20, ``batch_size`` = 32, ...). A split with fewer items than one batch gives a notice
  and a record saying so, not a failure.

Outputs are ``eval_metrics`` records (the metrics JSON + a length plot PNG).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipeline import Input, stage
from schemas.evaluation import EVAL_METRICS
from schemas.training import CHECKPOINT
from stages.evaluation.t2m_protocol import ProtocolParams

HML263_PORTS = {"shards": Input("hml263_shards"), "shard_set": Input("hml263_shard_set")}


@dataclass(frozen=True)
class EvaluatorTrainParams:
    preset: Literal["tiny", "paper"] = "tiny"
    max_steps: int = 50         # a pipeline check; paper: raise it (e.g. 30,000)
    batch_size: int = 32
    lr: float = 0.0             # 0: the preset's (tiny 2e-3, paper 1e-4)
    seed: int = 0
    temperature: float = 1.0
    hinge_weight: float = 0.0   # > 0 adds the released margin loss
    margin: float = 10.0
    min_length: int = 40
    max_length: int = 200


@dataclass(frozen=True)
class T2MEvalParams(ProtocolParams):
    """The protocol settings as ``[params.eval_t2mgpt]`` / ``[params.eval_t2mgpt_vq]``."""


def shard_set_stats(shard_set: dict) -> tuple[np.ndarray, np.ndarray]:
    s = shard_set["*"] if "*" in shard_set else shard_set
    for name in ("t2m_mean", "t2m_std"):
        if name not in s:
            raise ValueError(f"hml263_shard_set: no {name!r} statistics (has {sorted(s)})")
    return np.asarray(s["t2m_mean"], np.float64), np.asarray(s["t2m_std"], np.float64)


def _items(shards: Any, shard_set: dict, split: str, min_length: int, max_length: int, tmp: str):
    from stages.evaluation.t2m_protocol import load_items
    from stages.training.records import materialise

    folder = materialise(shards, shard_set["*"], Path(tmp) / "shards")
    return load_items(folder, split, min_length=min_length, max_length=max_length)


@stage(name="t2m_evaluator", version="1", inputs=HML263_PORTS, params=EvaluatorTrainParams, output=CHECKPOINT,
       granularity="global")
def train_evaluator_stage(shards: Any, shard_set: dict, params: EvaluatorTrainParams) -> dict:
    """Train our evaluator on the hml263 train split (a checkpoint record, kind ``t2m-evaluator``)."""
    import torch

    from stages.steps.action_evaluation import to_json
    from stages.evaluation.t2m_evaluator import train_evaluator
    from stages.training.records import state_to_record

    torch.set_num_threads(1)
    mean, std = shard_set_stats(shard_set)
    with tempfile.TemporaryDirectory(prefix="t2m_evaluator_") as tmp:
        items = _items(shards, shard_set, "train", params.min_length, params.max_length, tmp)
    if len(items) < 2:
        raise ValueError(f"t2m_evaluator: the hml263 train split has {len(items)} caption/motion items with "
                         f"{params.min_length} <= T < {params.max_length} frames; need at least 2")
    state, meta = train_evaluator(items, mean, std, preset=params.preset, max_steps=params.max_steps or None,
                                  batch_size=params.batch_size, lr=params.lr or None, temperature=params.temperature,
                                  hinge_weight=params.hinge_weight, margin=params.margin, seed=params.seed,
                                  max_motion_length=196)
    return state_to_record(state, {**meta, "params": to_json(vars(params)), "stats": "t2m_mean/t2m_std"})


def gpt_model(record: dict):
    """The T2M-GPT of a ``t2mgpt_gpt`` record, eval mode."""
    from stages.models.t2mgpt_gpt import GPT_PRESETS, GPTConfig, T2MGPT
    from stages.training.records import record_to_state

    cfg = record["meta"].get("config") or {}
    gpt = T2MGPT(GPTConfig(**cfg) if cfg else GPT_PRESETS[record["meta"]["preset"]])
    gpt.load_state_dict(record_to_state(record))
    return gpt.eval()


def text_encoder_of(meta: dict, weights: str | None = None, device: str = "cpu"):
    """The caption encoder a GPT checkpoint records (``{"name", "dim", ...}``)."""
    from stages.training.text_encoders import make_text_encoder

    enc = meta.get("text_encoder") or {"name": "hashing"}
    kind = str(enc.get("kind", enc.get("name", "hashing")))
    return make_text_encoder(kind, **({"dim": int(enc["dim"])} if "dim" in enc and kind == "hashing" else {}),
                             weights=weights, device=device)


def record_model(record: dict, stage: str) -> dict:
    from stages.evaluation.t2m_evaluator import record_digest

    meta = record["meta"]
    return {"stage": stage, "kind": meta.get("kind"), "preset": meta.get("preset"), "step": meta.get("step"),
            "config": meta.get("config"), "train_params": meta.get("params"),
            "text_encoder": meta.get("text_encoder"), "digest": record_digest(record),
            "digest_of": "the stage record's weight bytes"}


def _too_few(items: list, p: ProtocolParams, knob: str = "batch_size") -> str | None:
    if len(items) < max(2, p.batch_size):
        return (f"split {p.split!r} has {len(items)} items with {p.min_length} <= T < {p.max_length} frames, fewer "
                f"than one batch of {p.batch_size}; nothing evaluated (lower {knob})")
    return None


def run_protocol(mode: str, items: list, evaluator: Any, models: dict, params: ProtocolParams, *,
                 dataset: dict, device: str = "cpu", text_encoder_weights: str | None = None) -> dict:
    """The metrics JSON of one evaluation: ``mode`` ``generation`` (``models``: vq, gpt, stats and the
    GPT meta) or ``reconstruction`` (vq, stats)."""
    from stages.evaluation import t2m_protocol as tp

    mean, std = models["mean"], models["std"]
    if mode == "reconstruction":
        out = tp.evaluate_reconstruction(items, evaluator, tp.make_reconstruct(models["vq"], mean, std), params)
    else:
        encoder = text_encoder_of(models["gpt_meta"], text_encoder_weights, device)
        generate = tp.make_generate(models["vq"], models["gpt"], encoder, mean, std, categorical=params.categorical,
                                    max_motion_length=params.max_motion_length)
        out = tp.evaluate_generation(items, evaluator, generate, params, device=device)
        out["generation"] = {"sampling": "categorical" if params.categorical else "greedy",
                             "empty_sequences": generate.stats["empty"], "sequences": generate.stats["calls"],
                             "empty_fallback": "code 1 (as the reference's except branch)",
                             "text_encoder": encoder.describe()}
    out.update(mode=mode, protocol=tp.protocol_record(params, mode), evaluator=evaluator.describe(),
               dataset={**dataset, "split": params.split, **out.pop("counts")})
    return out


def _output(out: dict, title: str) -> dict:
    from stages.steps.action_evaluation import to_json
    from stages.evaluation.lengths import length_plot_png

    png = np.zeros(0, np.uint8)
    if out.get("lengths"):
        png = np.frombuffer(length_plot_png(out["lengths"], title), np.uint8).copy()
    return {"metrics": to_json(out), "length_plot_png": png}


def _evaluate(mode: str, shards: Any, shard_set: dict, vq: dict, evaluator: dict, params: T2MEvalParams,
              gpt: dict | None = None) -> dict:
    import torch

    from stages.steps.action_evaluation import skipped_output
    from stages.evaluation.t2m_evaluator import evaluator_from_record
    from stages.steps.t2mgpt import vq_model

    torch.set_num_threads(1)
    stage = "eval_t2mgpt" if mode == "generation" else "eval_t2mgpt_vq"
    model = record_model((gpt or vq)["*"], "t2mgpt_gpt" if gpt else "t2mgpt_vq")
    if gpt:
        model["vq"] = record_model(vq["*"], "t2mgpt_vq")
    dataset = {"view": "hml263", "source": {"stage": "hml263_shards"}, "stats": "t2m_mean/t2m_std"}
    with tempfile.TemporaryDirectory(prefix=f"{stage}_") as tmp:
        items = _items(shards, shard_set, params.split, params.min_length, params.max_length, tmp)
    reason = _too_few(items, params, f"[params.{stage}] batch_size")
    if reason:
        return skipped_output(reason, model=model, dataset={**dataset, "items": len(items)},
                              evaluator={"stage": "t2m_evaluator"})
    mean, std = shard_set_stats(shard_set)
    models = {"vq": vq_model(vq["*"]), "mean": mean, "std": std}
    if gpt:
        models.update(gpt=gpt_model(gpt["*"]), gpt_meta=gpt["*"]["meta"])
    ev = evaluator_from_record(evaluator["*"])
    out = run_protocol(mode, items, ev, models, params, dataset=dataset)
    out["model"] = model
    out["evaluator"]["stage"] = "t2m_evaluator"
    return _output(out, f"{stage}: mean length by real-length bucket")


@stage(name="eval_t2mgpt_vq", version="1",
       inputs={**HML263_PORTS, "vq": Input("t2mgpt_vq"), "evaluator": Input("t2m_evaluator")},
       params=T2MEvalParams, output=EVAL_METRICS, granularity="global")
def eval_vq_stage(shards: Any, shard_set: dict, vq: dict, evaluator: dict, params: T2MEvalParams) -> dict:
    """VQ-VAE reconstruction metrics (FID, retrieval, MPJPE mm) on the hml263 test split."""
    return _evaluate("reconstruction", shards, shard_set, vq, evaluator, params)


@stage(name="eval_t2mgpt", version="1",
       inputs={**HML263_PORTS, "vq": Input("t2mgpt_vq"), "gpt": Input("t2mgpt_gpt"), "evaluator": Input("t2m_evaluator")},
       params=T2MEvalParams, output=EVAL_METRICS, granularity="global")
def eval_gpt_stage(shards: Any, shard_set: dict, vq: dict, gpt: dict, evaluator: dict, params: T2MEvalParams) -> dict:
    """Text-to-motion metrics of the GPT + VQ-VAE on the hml263 test split."""
    return _evaluate("generation", shards, shard_set, vq, evaluator, params, gpt=gpt)

