"""Parameter summaries of the registered models and the ``motionpipe models summary`` command.

Models are built on torch's ``meta`` device (shapes only, no memory, no initialisation cost), so a
summary of the 228 M-parameter GPT takes well under a second. New models register a builder in
:data:`MODELS`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any, Callable

PRESETS = ("paper", "tiny")


def _build_vq(preset: str) -> tuple[Any, Any]:
    from stages.models.t2mgpt_vq import VQ_PRESETS, VQVAE

    cfg = VQ_PRESETS[preset]
    return VQVAE(cfg), cfg


def _build_gpt(preset: str) -> tuple[Any, Any]:
    from stages.models.t2mgpt_gpt import GPT_PRESETS, T2MGPT

    cfg = GPT_PRESETS[preset]
    return T2MGPT(cfg), cfg


def _build_umcvae(preset: str) -> tuple[Any, Any]:
    from stages.models.umcvae import build_umcvae

    return build_umcvae(preset)


def _build_dsag(preset: str) -> tuple[Any, Any]:
    from stages.models.dsag import build_for_summary

    return build_for_summary(preset)


# model name -> builder(preset) -> (torch module, its frozen config dataclass)
MODELS: dict[str, Callable[[str], tuple[Any, Any]]] = {
    "t2mgpt-vq": _build_vq,
    "t2mgpt-gpt": _build_gpt,
    "dsag": _build_dsag,
    "umcvae": _build_umcvae,
}


def summarize(name: str, preset: str = "paper") -> dict[str, Any]:
    """Parameter counts of model ``name`` at ``preset``.

    ``trainable``: parameters with ``requires_grad``; ``frozen``: the other parameters (the GPT's
    fixed sin-cos table); ``buffers``: tensors saved in the state dict that are not parameters
    (the VQ codebook, the GPT's causal masks); ``total`` = the three together.
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}")
    if preset not in PRESETS:
        raise ValueError(f"{name}: unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    import torch

    with torch.device("meta"):
        module, cfg = MODELS[name](preset)
    trainable = sum(p.numel() for p in module.parameters() if p.requires_grad)
    frozen = sum(p.numel() for p in module.parameters() if not p.requires_grad)
    param_ids = {id(p) for p in module.parameters()}
    buffers = sum(v.numel() for k, v in module.state_dict(keep_vars=True).items()
                  if isinstance(v, torch.Tensor) and id(v) not in param_ids and not k.endswith("_extra_state"))
    return {"model": name, "preset": preset, "trainable": trainable, "frozen": frozen, "buffers": buffers,
            "total": trainable + frozen + buffers, "config": dataclasses.asdict(cfg)}


def cmd_summary(args: argparse.Namespace) -> int:
    info = summarize(args.model, args.preset)
    if args.json:
        print(json.dumps(info, sort_keys=True))
        return 0
    print(f"{info['model']} ({info['preset']}): {info['trainable']:,} trainable, {info['frozen']:,} frozen, "
          f"{info['buffers']:,} in buffers, {info['total']:,} in all")
    print("  " + ", ".join(f"{k}={v}" for k, v in info["config"].items()))
    return 0


def summary_arguments(q: argparse.ArgumentParser) -> None:
    """``models summary MODEL --preset P [--json]``."""
    q.add_argument("model", choices=sorted(MODELS))
    q.add_argument("--preset", choices=PRESETS, default="paper", help="paper (README configuration; default) or tiny")
    q.add_argument("--json", action="store_true", help="one JSON object on stdout")
