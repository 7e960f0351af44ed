"""Training stages of the ``train_umcvae`` and ``train_dsag`` DAGs (docs/training.md).

Each trains on one shard view (materialised from the view's shard outputs) and stores the best
checkpoint as a record (``stages/training/records.py``); keyed like any stage, so an unchanged
configuration never retrains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pipeline import family, notice
from schemas.training import CHECKPOINT
from stages.training.harness import TrainParams
from stages.training.records import train_on_view


def untrained(shard_set: dict, kind: str) -> dict | None:
    """A placeholder record (and a notice) when the view has samples but none in its training
    split; sampling from it names the reason. (A view whose dataset is not configured never gets
    here: its stages have nothing to do.)"""
    samples = shard_set["*"]["manifest"].get("samples", {})
    if samples.get("train"):
        return None
    view = shard_set["*"]["manifest"]["dataset"]["view"]
    reason = f"view {view!r} has no training samples (splits: {dict(sorted(samples.items()))}); nothing trained"
    notice(reason)
    return {"weights": np.zeros(0, np.uint8), "meta": {"kind": kind, "skipped": reason}}


@dataclass(frozen=True)
class UMCVAETrainParams(TrainParams):
    batch_size: int = 16
    seed: int = 0
    lambda_kl: float = 1e-5  # 1e-5 HumanAct12, 1e-6 UESTC / BABEL (models_dsag_umcvae.md §3.3)


@family(version="1", params=UMCVAETrainParams, output=CHECKPOINT, granularity="global")
def train_umcvae_stage(shards: Any, shard_set: dict, params: UMCVAETrainParams) -> dict:
    """UM-CVAE on an ``actor_*`` view (the FiLM bank is kept with the weights)."""
    from stages.training.umcvae import train_umcvae

    empty = untrained(shard_set, "umcvae")
    if empty is not None:
        return empty
    return train_on_view(shards, shard_set, train_umcvae, "umcvae", params, extras=("bank",),
                         lambda_kl=params.lambda_kl)


@dataclass(frozen=True)
class DSAGTrainParams(TrainParams):
    batch_size: int = 16
    seed: int = 0
    kl: Literal["constant", "cyclic"] = "constant"  # constant as released; cyclic as the paper says


@family(version="1", params=DSAGTrainParams, output=CHECKPOINT, granularity="global")
def train_dsag_stage(shards: Any, shard_set: dict, params: DSAGTrainParams) -> dict:
    """DSAG on a ``dsag*`` view."""
    from stages.training.dsag import train_dsag

    empty = untrained(shard_set, "dsag")
    if empty is not None:
        return empty
    return train_on_view(shards, shard_set, train_dsag, "dsag", params, extras=("rest", "view_rot"), kl=params.kl)
