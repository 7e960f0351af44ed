"""The recognizer stages of the action DAGs (``recognizer_*``): the GRU feature extractor of a
view's action protocol, trained on the view's shards (``stages/evaluation/recognizer_training.py``)."""

from __future__ import annotations

from typing import Any

from pipeline import family
from schemas.training import CHECKPOINT
from stages.evaluation.recognizer_training import RecognizerParams, train_recognizer_record
from stages.steps.action_training import untrained


@family(version="1", params=RecognizerParams, output=CHECKPOINT, granularity="global")
def train_recognizer_stage(shards: Any, shard_set: dict, params: RecognizerParams) -> dict:
    """The recognizer of one view, trained on ``params.split``; a view without training samples
    gives a placeholder (``meta.skipped``) and a notice."""
    if params.split == "train":
        empty = untrained(shard_set, "recognizer")
        if empty is not None:
            return empty
    return train_recognizer_record(shards, shard_set, params)
