"""``motionpipe sample t2mgpt``: text -> GPT codes -> VQ-VAE features -> joints (``recover_from_ric``).

The checkpoints come from a workspace that ran ``train_t2mgpt`` (stages ``t2mgpt_vq`` and
``t2mgpt_gpt``; statistics from ``hml263_shard_set``) or from files written by ``motionpipe train``
(``--vq`` and ``--gpt``; the statistics the VQ-VAE was trained with are in its checkpoint, or
``--stats``: a shard folder with ``stats/t2m_mean.npy``, ``t2m_std.npy``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import numpy as np

from stages.cli import InputError


def generate(vq: Any, gpt: Any, text_encoder: Any, text: str, mean: np.ndarray, std: np.ndarray, *,
             seed: int = 0, categorical: bool = False) -> dict[str, np.ndarray]:
    """Codes (n,), features (4n, 263) and joints (4n, 22, 3) for one caption."""
    import torch

    from stages.features.hml263_recover import recover_from_ric

    generator = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        feature = text_encoder.encode([text]).float()
        codes = gpt.sample(feature, categorical=categorical, generator=generator)[0]
        if codes.numel() == 0:
            raise ValueError(f"the GPT ended the sequence at once for {text!r}: no motion (try --sample or a seed)")
        normalised = vq.decode(codes.reshape(1, -1).long())[0].numpy().astype(np.float64)
    features = (normalised * std.reshape(1, -1) + mean.reshape(1, -1)).astype(np.float32)
    return {"codes": codes.numpy().astype(np.int64), "features": features,
            "joints": np.asarray(recover_from_ric(features), np.float32)}


def _from_workspace(args: argparse.Namespace):
    from pipeline.workspace import Workspace
    from stages.models.t2mgpt_gpt import GPT_PRESETS, GPTConfig, T2MGPT
    from stages.steps.t2mgpt import vq_model, record_to_state
    from stages.training.text_encoders import make_text_encoder

    ws = Workspace.open(args.workspace)
    vq_out, gpt_out = ws.read_outputs("t2mgpt_vq"), ws.read_outputs("t2mgpt_gpt")
    sets = ws.read_outputs("hml263_shard_set")
    if "*" not in vq_out or "*" not in gpt_out or "*" not in sets:
        note = ws.stage_note("t2mgpt_gpt")
        if note:
            raise InputError(f"no trained T2M-GPT in this workspace: t2mgpt_gpt had {note}")
        raise InputError("no trained T2M-GPT in this workspace: run the train_t2mgpt DAG first "
                         "(or pass --vq, --gpt and --stats)")
    vq = vq_model(vq_out["*"])
    record = gpt_out["*"]
    cfg = record["meta"].get("config") or {}
    gpt = T2MGPT(GPTConfig(**cfg) if cfg else GPT_PRESETS[record["meta"]["preset"]])
    gpt.load_state_dict(record_to_state(record))
    encoder = record["meta"].get("text_encoder") or {"name": "hashing"}
    text_encoder = make_text_encoder(encoder.get("kind", encoder.get("name", "hashing")),
                                     **({"dim": encoder["dim"]} if "dim" in encoder else {}))
    stats = sets["*"]
    return vq, gpt.eval(), text_encoder, stats["t2m_mean"], stats["t2m_std"]


def _from_files(args: argparse.Namespace):
    from stages.training.checkpoint import build_from_checkpoint, load_checkpoint
    from stages.training.text_encoders import make_text_encoder

    if not (args.vq and args.gpt):
        raise InputError("sample t2mgpt: pass --vq and --gpt together (or run in a workspace that ran train_t2mgpt)")
    for path in (args.vq, args.gpt):
        if not Path(path).exists():
            raise InputError(f"{path}: no such checkpoint")
    if args.stats:
        stats = Path(args.stats) / "stats"
        try:
            mean, std = np.load(stats / "t2m_mean.npy"), np.load(stats / "t2m_std.npy")
        except OSError as exc:
            raise InputError(f"{stats}: no t2m_mean.npy / t2m_std.npy ({exc})") from None
    else:  # the statistics the VQ-VAE was trained with, stored in its checkpoint
        vq_stats = load_checkpoint(args.vq).get("stats")
        if not vq_stats:
            raise InputError(f"{args.vq}: the checkpoint stores no statistics; pass --stats SHARDS")
        mean, std = vq_stats["mean"].numpy(), vq_stats["std"].numpy()
    gpt_ckpt = load_checkpoint(args.gpt)
    encoder = gpt_ckpt.get("text_encoder") or {"name": "hashing"}
    text_encoder = make_text_encoder(encoder.get("kind", encoder.get("name", "hashing")),
                                     **({"dim": encoder["dim"]} if "dim" in encoder else {}))
    return (build_from_checkpoint(args.vq).eval(), build_from_checkpoint(args.gpt).eval(), text_encoder,
            mean, std)


def cmd_sample(args: argparse.Namespace) -> int:
    if args.model != "t2mgpt":
        from stages.cli.action_sample import cmd_sample_action

        return cmd_sample_action(args)
    if not args.text:
        raise InputError("sample t2mgpt: --text is required")
    vq, gpt, text_encoder, mean, std = _from_files(args) if args.vq or args.gpt else _from_workspace(args)
    try:
        out = generate(vq, gpt, text_encoder, args.text, np.asarray(mean, np.float64), np.asarray(std, np.float64),
                       seed=args.seed, categorical=args.sample)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    target = Path(args.output)
    target.parent.mkdir(parents=True, exist_ok=True)
    stem = target.with_suffix("") if target.suffix == ".npy" else target
    written = []
    for name, array in (("joints", out["joints"]), ("features", out["features"]), ("codes", out["codes"])):
        path = target if name == "joints" else Path(f"{stem}.{name}.npy")
        tmp = path.with_name(f".{path.name}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, array)
        os.replace(tmp, path)
        written.append(str(path))
    print(f"{args.text!r}: {len(out['codes'])} codes -> {out['joints'].shape[0]} frames; " + ", ".join(written))
    return 0


def sample_arguments(p: argparse.ArgumentParser) -> None:
    """``motionpipe sample t2mgpt|umcvae|dsag``."""
    from stages.cli.action_sample import add_arguments

    p.add_argument("model", choices=["t2mgpt", "umcvae", "dsag"])
    p.add_argument("--text", help="t2mgpt: the caption")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npy",
                   help="joints (T, 22, 3); OUT.features.npy (T, 263) and OUT.codes.npy beside it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample", action="store_true", help="multinomial sampling (default: greedy)")
    p.add_argument("--vq", metavar="CKPT", help="a VQ-VAE checkpoint from 'motionpipe train' (default: the workspace's)")
    p.add_argument("--gpt", metavar="CKPT", help="a GPT checkpoint from 'motionpipe train'")
    p.add_argument("--stats", metavar="SHARDS", help="with --vq/--gpt: the hml263 shard folder whose t2m_mean/t2m_std "
                                                      "to use (default: the statistics stored in the VQ checkpoint)")
    add_arguments(p)
