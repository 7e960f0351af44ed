"""Training checkpoints that load with ``torch.load(weights_only=True)``.

A checkpoint is a dict of plain tensors, numbers, strings, lists and dicts::

    {"format": "motionpipe-checkpoint", "version": 1, "kind": "t2mgpt-vq" | "t2mgpt-gpt",
     "model": state_dict, "optimizer": ..., "scheduler": ..., "step": int, "config": dict (model),
     "preset": str, "train": dict (hyper-parameters), "rng": {"torch", "cuda", "numpy", "python"},
     "best_val": float | None, "val_loss": float | None, "world_size": int,
     "stats": {"mean", "std"} (VQ: the normalisation it was trained with),
     "text_encoder": {"name", "dim", ...} (GPT)}

Files are written to a temporary name and renamed, so a crash never leaves half a checkpoint.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "motionpipe-checkpoint"
VERSION = 1
KINDS = ("t2mgpt-vq", "t2mgpt-gpt", "dsag", "umcvae")


def rng_state() -> dict:
    """torch (CPU and CUDA), numpy and python global RNG states as tensors and numbers."""
    import torch

    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    cuda = [s.clone() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_initialized() else []
    return {"torch": torch.get_rng_state(), "cuda": cuda,
            "numpy": {"kind": str(kind), "keys": torch.from_numpy(np.asarray(keys, np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "python": {"version": int(version), "state": torch.tensor(internal, dtype=torch.int64),
                       "gauss": None if gauss is None else float(gauss)}}


def set_rng_state(state: dict) -> None:
    """Restore what :func:`rng_state` returned."""
    import torch

    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["state"].tolist()), p["gauss"]))


def save_checkpoint(path: str | os.PathLike, checkpoint: dict) -> Path:
    """Write ``checkpoint`` atomically (temporary file + rename)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save({"format": FORMAT, "version": VERSION, **checkpoint}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu", kind: str | None = None) -> dict:
    """A checkpoint written by :func:`save_checkpoint` (``torch.load(weights_only=True)``); with
    ``kind``, one of that model only."""
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, OSError) as exc:
        raise ValueError(f"{path}: not a readable checkpoint ({exc})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or ckpt.get("kind") not in KINDS:
        raise ValueError(f"{path}: not a motionpipe checkpoint (format/kind missing)")
    if kind is not None and ckpt["kind"] != kind:
        raise ValueError(f"{path}: a {ckpt['kind']} checkpoint, not {kind}")
    return ckpt


def build_from_checkpoint(path: str | os.PathLike, map_location: Any = "cpu"):
    """The trained module of a checkpoint (``VQVAE`` or ``T2MGPT``), weights loaded, in eval mode."""
    ckpt = load_checkpoint(path, map_location)
    if ckpt["kind"] == "t2mgpt-vq":
        from stages.models.t2mgpt_vq import VQVAE, VQConfig

        model = VQVAE(VQConfig(**ckpt["config"]))
    else:
        from stages.models.t2mgpt_gpt import T2MGPT, GPTConfig

        model = T2MGPT(GPTConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()
