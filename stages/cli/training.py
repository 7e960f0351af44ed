"""``motionpipe train t2mgpt-vq | t2mgpt-codes | t2mgpt-gpt | umcvae | dsag``: trainers on shard folders.

Registered by the command table of ``stages.cli`` (``*_arguments``, ``cmd_*``; :func:`register` adds
its entry to a parser built elsewhere). Heavy imports happen in the commands; errors
(``ValueError``) print ``motionpipe: error: ...`` and exit with status 2.
Distributed: launch the same command with ``torchrun --nproc-per-node N -m pipeline train ...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

PRESETS = ("tiny", "paper")
TEXT_ENCODERS = ("hashing", "clip", "minilm")


def _fail(exc: Exception) -> int:
    print(f"motionpipe: error: {exc}", file=sys.stderr)
    return 2


def _summary(result) -> None:
    best = f", best {result.best}" if result.best is not None else ""
    print(f"{result.out_dir}: {result.steps} steps, last {result.last}{best}, metrics {result.metrics}")


def cmd_vq(args: argparse.Namespace) -> int:
    from stages.training.t2mgpt import train_vq

    try:
        result = train_vq(Path(args.shards), Path(args.out), preset=args.preset, max_steps=args.max_steps,
                          batch_size=args.batch_size, seed=args.seed, device=args.device, resume=args.resume,
                          aux_dims=args.aux_dims, progress=not args.no_progress, num_workers=args.workers,
                          log_every=args.log_every)
    except ValueError as exc:
        return _fail(exc)
    _summary(result)
    return 0


def cmd_gpt(args: argparse.Namespace) -> int:
    from stages.training.t2mgpt import train_gpt

    try:
        result = train_gpt(Path(args.shards), Path(args.out), preset=args.preset, text_encoder=args.text_encoder,
                           text_encoder_weights=args.text_encoder_weights, max_steps=args.max_steps,
                           batch_size=args.batch_size, pkeep=args.pkeep, seed=args.seed, device=args.device,
                           resume=args.resume, progress=not args.no_progress, log_every=args.log_every)
    except ValueError as exc:
        return _fail(exc)
    _summary(result)
    return 0


def cmd_codes(args: argparse.Namespace) -> int:
    from stages.training.t2mgpt import write_code_shards

    try:
        manifest = write_code_shards(Path(args.vq), Path(args.shards), Path(args.out), device=args.device,
                                     min_length=args.min_length, max_length=args.max_length)
    except ValueError as exc:
        return _fail(exc)
    counts = ", ".join(f"{k}={v}" for k, v in sorted(manifest["samples"].items()))
    print(f"{args.out}: {counts} code sequences")
    return 0


def cmd_action_model(args: argparse.Namespace) -> int:
    """``train umcvae`` / ``train dsag`` on an actor_* / dsag* shard folder."""
    try:
        if args.train_command == "umcvae":
            from stages.training.umcvae import train_umcvae

            result = train_umcvae(Path(args.shards), Path(args.out), preset=args.preset, max_steps=args.max_steps,
                                  batch_size=args.batch_size, seed=args.seed, device=args.device,
                                  resume=args.resume, lambda_kl=args.lambda_kl, progress=not args.no_progress)
        else:
            from stages.training.dsag import train_dsag

            result = train_dsag(Path(args.shards), Path(args.out), preset=args.preset, max_steps=args.max_steps,
                                batch_size=args.batch_size, seed=args.seed, device=args.device,
                                resume=args.resume, kl=args.kl, progress=not args.no_progress)
    except ValueError as exc:
        return _fail(exc)
    _summary(result)
    return 0


def _common(q: argparse.ArgumentParser) -> None:
    q.add_argument("--shards", required=True, metavar="DIR")
    q.add_argument("--out", required=True, metavar="DIR", help="run folder: last.pt, best.pt, metrics.jsonl, run.json")
    q.add_argument("--preset", choices=PRESETS, default="tiny", help="model + recipe (default tiny)")
    q.add_argument("--max-steps", type=int, metavar="N", help="optimiser steps in total (default: the preset's)")
    q.add_argument("--batch-size", type=int, metavar="N", help="global batch (split across ranks)")
    q.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="default cpu")
    q.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    q.add_argument("--seed", type=int, default=123)
    q.add_argument("--log-every", type=int, metavar="N", help="steps per metrics line (default: the preset's)")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    """Add ``train t2mgpt-vq|t2mgpt-codes|t2mgpt-gpt|umcvae|dsag`` (its entry of the ``stages.cli`` table) to ``sub``."""
    from stages.cli import add_command

    add_command(sub, "train")


def vq_arguments(q: argparse.ArgumentParser) -> None:
    _common(q)
    q.add_argument("--aux-dims", choices=["ric", "velocity", "none"],
                   help="auxiliary loss dims: ric = 4:67 (the reference's 'velocity' loss, default), "
                        "velocity = 193:259")
    q.add_argument("--workers", type=int, default=0, metavar="N", help="DataLoader workers (default 0)")


def codes_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument("--vq", required=True, metavar="CKPT", help="a t2mgpt-vq checkpoint (last.pt / best.pt)")
    q.add_argument("--shards", required=True, metavar="HML263_DIR")
    q.add_argument("--out", required=True, metavar="CODES_DIR")
    q.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    q.add_argument("--min-length", type=int, default=1, metavar="T",
                   help="skip clips with fewer feature frames (the reference: 40)")
    q.add_argument("--max-length", type=int, metavar="T", help="skip longer clips (the reference: 199)")


def gpt_arguments(q: argparse.ArgumentParser) -> None:
    _common(q)
    q.add_argument("--text-encoder", choices=TEXT_ENCODERS, default="hashing",
                   help="caption features: hashing (built in), clip (local weights), minilm (local folder)")
    q.add_argument("--text-encoder-weights", metavar="PATH",
                   help="clip: the weights file (e.g. ViT-B-32.pt); minilm: the model folder")
    q.add_argument("--pkeep", type=float, metavar="P", help="probability of keeping an input code (-1: drawn "
                                                            "per batch; default: the preset's, 0.5)")


def umcvae_arguments(q: argparse.ArgumentParser) -> None:
    _common(q)
    q.add_argument("--lambda-kl", type=float, default=1e-5, help="KL weight (1e-5 HumanAct12, 1e-6 UESTC/BABEL)")


def dsag_arguments(q: argparse.ArgumentParser) -> None:
    _common(q)
    q.add_argument("--kl", choices=["constant", "cyclic"], default="constant",
                   help="KL weight: constant as released (default) or cyclically annealed as the paper says")
