"""Stages of the ``train_t2mgpt`` DAG (dags/train_t2mgpt.py; docs/training.md).

``hml263`` shards -> ``t2mgpt_vq`` (global: trains the VQ-VAE) -> ``t2mgpt_tokens`` (per clip:
the clip's codes) -> the ``t2m_codes`` shard view -> ``t2mgpt_gpt`` (global: trains the GPT on codes
+ captions). A training stage is keyed like any other (its input digests, params and code), so an
unchanged configuration never retrains. Checkpoints are stored as records: the state dict as
``np.savez`` bytes (deterministic) plus the checkpoint's metadata.
"""

from __future__ import annotations

import io
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipeline import Array, Json, Schema

CHECKPOINT = Schema(name="t2mgpt_checkpoint", version="1",
                    fields={"weights": Array("uint8", (None,)), "meta": Json()})
TOKENS = Schema(name="t2mgpt_tokens", version="1", fields={"codes": Array("int64", (None,)), "meta": Json()})


def _materialise(shards: Any, shard_set: dict, folder: Path) -> Path:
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
    for key, value in sorted(checkpoint.items()):
        if torch.is_tensor(value):
            arrays[key] = value.detach().cpu().numpy()
        elif isinstance(value, dict) and all(torch.is_tensor(v) for v in value.values()):
            extra.append(key)
            arrays.update((f"{key}{_EXTRA}{name}", v.detach().cpu().numpy()) for name, v in sorted(value.items()))
        else:
            raise TypeError(f"state entry {key!r}: cannot store a {type(value).__name__}")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return {"weights": np.frombuffer(buf.getvalue(), np.uint8).copy(), "meta": {**meta, "extra_state": extra}}


def record_to_state(record: dict) -> dict[str, Any]:
    """The state dict (torch tensors, extra state regrouped) of a checkpoint record."""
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


def _trained_record(result: Any, kind: str, params: Any) -> dict:
    from stages.training.checkpoint import load_checkpoint

    path = result.best if result.best is not None else result.last
    ckpt = load_checkpoint(path)
    meta = {"kind": kind, "preset": ckpt.get("preset"), "config": _jsonable(ckpt.get("config", {})),
            "step": int(ckpt.get("step", result.steps)), "params": _jsonable(vars(params)),
            "text_encoder": _jsonable(ckpt.get("text_encoder")), "checkpoint": Path(path).name}
    return state_to_record(ckpt["model"], meta)


@dataclass(frozen=True)
class VQTrainParams:
    preset: Literal["tiny", "paper"] = "tiny"
    max_steps: int = 300
    batch_size: int = 32
    seed: int = 123


def train_vq_stage(shards: Any, shard_set: dict, params: VQTrainParams) -> dict:
    """Train the VQ-VAE on the hml263 shards (64-frame windows, feat_bias statistics)."""
    from stages.training.t2mgpt import train_vq

    with tempfile.TemporaryDirectory(prefix="t2mgpt_vq_") as tmp:
        data = _materialise(shards, shard_set["*"], Path(tmp) / "shards")
        result = train_vq(data, Path(tmp) / "run", preset=params.preset, max_steps=params.max_steps,
                          batch_size=params.batch_size, seed=params.seed, device="cpu", progress=False)
        return _trained_record(result, "t2mgpt-vq", params)


def _vq_model(record: dict):
    from stages.models.t2mgpt_vq import VQ_PRESETS, VQConfig, VQVAE

    cfg = record["meta"].get("config") or {}
    model = VQVAE(VQConfig(**cfg) if cfg else VQ_PRESETS[record["meta"]["preset"]])
    model.load_state_dict(record_to_state(record))
    return model.eval()


def tokens_stage(sample: dict, vq: dict, stats: dict) -> dict:
    """One hml263 sample's VQ codes (normalised with the feat_bias statistics it was trained on)."""
    import torch

    from stages.training.t2mgpt import tokenize

    torch.set_num_threads(1)
    shard_set = stats["*"] if "*" in stats else stats
    mean, std = shard_set["t2m_mean"].reshape(1, -1), shard_set["t2m_std"].reshape(1, -1)
    motion = (sample["motion"] - mean) / std
    with torch.no_grad():
        codes = tokenize(_vq_model(vq), motion.astype(np.float32), unit_length=4)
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
class GPTTrainParams:
    preset: Literal["tiny", "paper"] = "tiny"
    max_steps: int = 300
    batch_size: int = 32
    seed: int = 123
    pkeep: float = 0.5
    text_encoder: Literal["hashing", "clip", "minilm"] = "hashing"


def train_gpt_stage(shards: Any, shard_set: dict, params: GPTTrainParams) -> dict:
    """Train the GPT on the code shards and their captions."""
    from stages.training.t2mgpt import train_gpt

    with tempfile.TemporaryDirectory(prefix="t2mgpt_gpt_") as tmp:
        data = _materialise(shards, shard_set["*"], Path(tmp) / "codes")
        result = train_gpt(data, Path(tmp) / "run", preset=params.preset, text_encoder=params.text_encoder,
                           max_steps=params.max_steps, batch_size=params.batch_size, pkeep=params.pkeep,
                           seed=params.seed, device="cpu", progress=False)
        return _trained_record(result, "t2mgpt-gpt", params)
