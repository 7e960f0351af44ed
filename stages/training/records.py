"""Shared pieces of the training stages (T2M-GPT, UM-CVAE, DSAG): a view's shard outputs written
as a shard folder for the trainers, and checkpoints stored as stage outputs (the model's tensors as
deterministic ``np.savez`` bytes, the rest as JSON metadata).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np


def materialise(shards: Any, shard_set: dict, folder: Path) -> Path:
    """Write a view's shard outputs as a shard folder (what the trainers read)."""
    from stages.shards.format import write_shard_set

    splits: dict[str, list[tuple[bytes, dict]]] = {}
    for group in sorted(shards):
        rec = shards[group]
        splits.setdefault(group.split("/", 1)[0], []).append((rec["data"].tobytes(), rec["index"]))
    stats = {k: v for k, v in shard_set.items() if k != "manifest"}
    write_shard_set(folder, shard_set["manifest"]["dataset"], splits, stats or None)
    return folder


_EXTRA = "::"  # npz name of an extra-state tensor: "<state key>::<name>"


def state_to_record(checkpoint: dict[str, Any], meta: dict[str, Any]) -> dict:
    """A model state dict as deterministic npz bytes + JSON metadata. Modules' extra state (a dict
    of tensors, e.g. the quantizer's EMA sums) is stored as ``<key>::<name>`` arrays."""
    import torch

    arrays: dict[str, np.ndarray] = {}
    extra: list[str] = []
    plain: dict[str, dict[str, Any]] = {}  # non-tensor members of dict entries (e.g. the bank's clip keys)
    for key, value in sorted(checkpoint.items()):
        if torch.is_tensor(value):
            arrays[key] = value.detach().cpu().numpy()
        elif isinstance(value, dict):
            extra.append(key)
            for name, v in sorted(value.items()):
                if torch.is_tensor(v):
                    arrays[f"{key}{_EXTRA}{name}"] = v.detach().cpu().numpy()
                else:
                    plain.setdefault(key, {})[name] = _jsonable(v)
        else:
            raise TypeError(f"state entry {key!r}: cannot store a {type(value).__name__}")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return {"weights": np.frombuffer(buf.getvalue(), np.uint8).copy(),
            "meta": {**meta, "extra_state": extra, "extra_plain": plain}}


def record_to_state(record: dict) -> dict[str, Any]:
    """The model state dict (torch tensors, extra state regrouped) of a checkpoint record."""
    return {k: v for k, v in _load_state(record).items() if not k.startswith(EXTRA_PREFIX)}


def _load_state(record: dict) -> dict[str, Any]:
    import torch

    state: dict[str, Any] = {}
    with np.load(io.BytesIO(record["weights"].tobytes()), allow_pickle=False) as z:
        for name in z.files:
            value = torch.from_numpy(z[name].copy())
            if _EXTRA in name:
                key, sub = name.split(_EXTRA, 1)
                state.setdefault(key, {})[sub] = value
            else:
                state[name] = value
    for key, values in (record["meta"].get("extra_plain") or {}).items():
        state.setdefault(key, {}).update(values)
    return state


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        return value.item()
    return value if isinstance(value, (str, int, float, bool)) or value is None else str(value)


def train_on_view(shards: Any, shard_set: dict, train: Any, kind: str, params: Any,
                  extras: tuple[str, ...] = (), **kwargs: Any) -> dict:
    """A training stage's body: the view's shards written to a temporary folder, ``train(folder,
    run_folder, preset=, max_steps=, batch_size=, seed=, device="cpu", progress=False, **kwargs)``,
    and its best checkpoint as a record (:func:`trained_record`)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix=f"{kind}_") as tmp:
        data = materialise(shards, shard_set["*"], Path(tmp) / "shards")
        result = train(data, Path(tmp) / "run", preset=params.preset, max_steps=params.max_steps,
                       batch_size=params.batch_size, seed=params.seed, device="cpu", progress=False, **kwargs)
        return trained_record(result, kind, params, extras=extras)


EXTRA_PREFIX = "@"  # checkpoint entries beside the model (e.g. UM-CVAE's FiLM bank) in a record


def trained_record(result: Any, kind: str, params: Any, extras: tuple[str, ...] = ()) -> dict:
    """A trainer's best (else last) checkpoint as a record: the model's tensors, the ``extras``
    entries (tensors or dicts of tensors), and the config, preset, step and params as metadata."""
    from stages.training.checkpoint import load_checkpoint

    path = result.best if result.best is not None else result.last
    ckpt = load_checkpoint(path)
    meta = {"kind": kind, "preset": ckpt.get("preset"), "config": _jsonable(ckpt.get("config", {})),
            "step": int(ckpt.get("step", result.steps)), "params": _jsonable(vars(params)),
            "text_encoder": _jsonable(ckpt.get("text_encoder")), "checkpoint": Path(path).name}
    state = dict(ckpt["model"])
    state.update((EXTRA_PREFIX + entry, ckpt[entry]) for entry in extras if entry in ckpt)
    return state_to_record(state, meta)


def record_extras(record: dict) -> dict[str, Any]:
    """The ``extras`` entries of a :func:`trained_record` (``record_to_state`` leaves them out)."""
    return {k[len(EXTRA_PREFIX):]: v for k, v in _load_state(record).items() if k.startswith(EXTRA_PREFIX)}


def checkpoint_from_record(record: dict, path: Path) -> Path:
    """A training stage's checkpoint record (``stages/training/records.py``) saved as a checkpoint file
    that ``sample_umcvae`` / ``sample_dsag`` read."""
    from stages.training.checkpoint import save_checkpoint

    meta = record["meta"]
    ckpt = {"kind": meta["kind"], "model": record_to_state(record), "config": meta["config"],
            "preset": meta["preset"], "step": meta["step"], **record_extras(record)}
    return save_checkpoint(path, ckpt)
