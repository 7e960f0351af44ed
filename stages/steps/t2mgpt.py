"""Stages of the ``train_t2mgpt`` DAG (dags/train_t2mgpt.py; docs/training.md).

``hml263`` shards -> ``t2mgpt_vq`` (global: trains the VQ-VAE) -> ``t2mgpt_tokens`` (per clip:
the clip's codes) -> the ``t2m_codes`` shard view -> ``t2mgpt_gpt`` (global: trains the GPT on codes
+ captions). A training stage is keyed like any other (its input digests, params and code), so an
unchanged configuration never retrains. Checkpoints are stored as records: the state dict as
``np.savez`` bytes (deterministic) plus the checkpoint's metadata.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pipeline import Input, stage
from schemas.training import CHECKPOINT, TOKENS
from stages.training.harness import TrainParams
from stages.training.records import record_to_state, train_on_view

__all__ = ["CHECKPOINT", "TOKENS", "record_to_state"]


@dataclass(frozen=True)
class VQTrainParams(TrainParams):
    """The VQ-VAE stage's settings: the common ones (preset, max_steps, batch_size, seed)."""


@stage(name="t2mgpt_vq", version="1", inputs={"shards": Input("hml263_shards"), "shard_set": Input("hml263_shard_set")},
       params=VQTrainParams, output=CHECKPOINT, granularity="global")
def train_vq_stage(shards: Any, shard_set: dict, params: VQTrainParams) -> dict:
    """Train the VQ-VAE on the hml263 shards (64-frame windows, feat_bias statistics)."""
    from stages.training.t2mgpt import train_vq

    return train_on_view(shards, shard_set, train_vq, "t2mgpt-vq", params)


def vq_model(record: dict):
    from stages.models.t2mgpt_vq import VQ_PRESETS, VQConfig, VQVAE

    cfg = record["meta"].get("config") or {}
    model = VQVAE(VQConfig(**cfg) if cfg else VQ_PRESETS[record["meta"]["preset"]])
    model.load_state_dict(record_to_state(record))
    return model.eval()


@stage(name="t2mgpt_tokens", version="1",
       inputs={"sample": Input("hml263_samples"), "vq": Input("t2mgpt_vq", broadcast=True),
               "stats": Input("hml263_shard_set", broadcast=True)},
       output=TOKENS)
def tokens_stage(sample: dict, vq: dict, stats: dict) -> dict:
    """One hml263 sample's VQ codes (normalised with the feat_bias statistics it was trained on)."""
    import torch

    from stages.training.t2mgpt import tokenize

    torch.set_num_threads(1)
    shard_set = stats["*"] if "*" in stats else stats
    mean, std = shard_set["t2m_mean"].reshape(1, -1), shard_set["t2m_std"].reshape(1, -1)
    motion = (sample["motion"] - mean) / std
    with torch.no_grad():
        codes = tokenize(vq_model(vq), motion.astype(np.float32), unit_length=4)
    meta = sample["meta"]
    return {"codes": np.asarray(codes, np.int64),
            "meta": {"clip_id": meta["clip_id"], "split": meta["split"], "captions": meta["captions"],
                     "length": int(len(codes)), "frames": int(meta["length"]), "source": meta.get("source")}}


def code_sample(tokens: dict) -> tuple[str, dict, dict] | None:
    """The ``t2m_codes`` view: one clip's codes and captions."""
    meta = tokens["meta"]
    if not meta["captions"] or len(tokens["codes"]) == 0:
        return None
    return meta["split"], {"codes": tokens["codes"]}, dict(meta)


@dataclass(frozen=True)
class GPTTrainParams(TrainParams):
    pkeep: float = 0.5
    text_encoder: Literal["hashing", "clip", "minilm"] = "hashing"


@stage(name="t2mgpt_gpt", version="1",
       inputs={"shards": Input("t2m_codes_shards"), "shard_set": Input("t2m_codes_shard_set")},
       params=GPTTrainParams, output=CHECKPOINT, granularity="global")
def train_gpt_stage(shards: Any, shard_set: dict, params: GPTTrainParams) -> dict:
    """Train the GPT on the code shards and their captions."""
    from stages.training.t2mgpt import train_gpt

    return train_on_view(shards, shard_set, train_gpt, "t2mgpt-gpt", params, text_encoder=params.text_encoder,
                         pkeep=params.pkeep)
