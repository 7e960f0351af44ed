"""``motionpipe eval`` for T2M-GPT checkpoints (called by ``stages/cli/evaluation.py``).

``MODEL_CHECKPOINT`` is a ``motionpipe train t2mgpt-vq|t2mgpt-gpt`` file or the workspace stage
``t2mgpt_vq`` / ``t2mgpt_gpt``. A VQ-VAE runs the reconstruction protocol, a GPT the generation
protocol (with ``--vq FILE``, or the workspace's ``t2mgpt_vq``). ``--dataset``: a shard folder or a
workspace view (default ``hml263``). Evaluator: ``--official-evaluator PATH --glove DIR`` (the released
text-to-motion files), else ``--evaluator FILE_OR_STAGE`` (default: the workspace's ``t2m_evaluator``).
The normalisation is the VQ-VAE's (its checkpoint's statistics, or the view's ``t2m_mean``/``t2m_std``).
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from stages.cli import InputError

STAGES = ("t2mgpt_vq", "t2mgpt_gpt")


def add_t2m_arguments(parser: Any) -> None:
    """The T2M-only options of ``motionpipe eval`` (``--seeds``, ``--split``, ``--dataset``,
    ``--evaluator``, ``--diversity-pairs``, ``--multimodality-pairs`` are shared)."""
    parser.add_argument("--vq", metavar="CKPT", help="t2mgpt-gpt file: its VQ-VAE checkpoint (default: the "
                                                     "workspace's t2mgpt_vq)")
    parser.add_argument("--official-evaluator", metavar="PATH",
                        help="the released text-to-motion evaluator: finest.tar or a checkpoints folder holding "
                             "text_mot_match/model/finest.tar (needs --glove)")
    parser.add_argument("--glove", metavar="DIR",
                        help="folder with our_vab_data.npy, our_vab_words.pkl, our_vab_idx.pkl")
    parser.add_argument("--official-meta", metavar="DIR",
                        help="the official evaluator's normalisation (meta/mean.npy, std.npy; default: the "
                             "VQ-VAE's statistics)")
    parser.add_argument("--batch-size", type=int, default=32, metavar="N", help="R-precision batch (default 32)")
    parser.add_argument("--mm-texts", type=int, default=100, metavar="N",
                        help="multimodality: captions with 30 generations each (default 100; 0 = off)")
    parser.add_argument("--mm-generations", type=int, default=30, metavar="N",
                        help="generations per caption (default 30)")
    parser.add_argument("--greedy", action="store_true", help="greedy decoding (default: sampling, as GPT_eval_multi)")
    parser.add_argument("--min-length", type=int, default=40, metavar="T", help="frames (default 40; KIT 24)")
    parser.add_argument("--max-length", type=int, default=200, metavar="T", help="frames, exclusive (default 200)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--text-encoder-weights", metavar="PATH", help="the GPT's CLIP/MiniLM weights, if it uses one")


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def _workspace_record(args: argparse.Namespace, stage: str, what: str = "stage") -> dict:
    from stages.cli.eval_inputs import stage_record

    return stage_record(args, stage, what, "run 'motionpipe run --dag train_t2mgpt' first, or pass files")


def _file_model(path: Path, want: str | None, device: str) -> tuple[Any, dict, dict]:
    from stages.training.checkpoint import build_from_checkpoint, load_checkpoint

    try:
        ckpt = load_checkpoint(path)
    except ValueError as exc:
        raise InputError(f"eval: {exc}") from None
    if want and ckpt.get("kind") != want:
        raise InputError(f"eval: {path}: a {ckpt.get('kind')} checkpoint, not {want}")
    info = {"file": str(path), "kind": ckpt.get("kind"), "preset": ckpt.get("preset"), "step": ckpt.get("step"),
            "digest": _sha256_file(path), "digest_of": "the checkpoint file's bytes"}
    return build_from_checkpoint(path).to(device).eval(), ckpt, info


def resolve_models(args: argparse.Namespace) -> tuple[str, dict, dict]:
    """(mode, models for :func:`stages.steps.t2m_evaluation.run_protocol`, the JSON's ``model``)."""
    from stages.steps.t2m_evaluation import gpt_model, record_model, shard_set_stats
    from stages.steps.t2mgpt import vq_model

    device = args.device
    target = Path(args.checkpoint)
    if target.is_file():
        model, ckpt, info = _file_model(target, None, device)
        kind = ckpt.get("kind")
        if kind not in ("t2mgpt-vq", "t2mgpt-gpt"):
            raise InputError(f"eval: {target}: a {kind} checkpoint, not a T2M-GPT VQ-VAE or GPT")
        if kind == "t2mgpt-vq":
            vq, vq_ckpt, models = model, ckpt, {}
        else:
            info["text_encoder"] = ckpt.get("text_encoder")
            models = {"gpt": model, "gpt_meta": {"text_encoder": ckpt.get("text_encoder")}}
            if args.vq:
                vq, vq_ckpt, info["vq"] = _file_model(Path(args.vq), "t2mgpt-vq", device)
            else:
                try:
                    rec = _workspace_record(args, "t2mgpt_vq")
                except InputError as exc:
                    raise InputError(f"{exc}; with a GPT checkpoint file, pass --vq CKPT (its VQ-VAE)") from None
                vq, vq_ckpt, info["vq"] = vq_model(rec).to(device), None, record_model(rec, "t2mgpt_vq")
        if vq_ckpt is not None:
            stats = vq_ckpt.get("stats")
            if not stats:
                raise InputError("eval: the VQ-VAE checkpoint stores no statistics to normalise with")
            mean, std = stats["mean"].numpy(), stats["std"].numpy()
        else:
            mean, std = shard_set_stats(_workspace_record(args, "hml263_shard_set"))
    elif args.checkpoint in STAGES:
        rec = _workspace_record(args, args.checkpoint)
        info = record_model(rec, args.checkpoint)
        kind = rec["meta"].get("kind")
        models = {}
        if kind == "t2mgpt-gpt":
            models = {"gpt": gpt_model(rec).to(device), "gpt_meta": rec["meta"]}
            vq_rec = _workspace_record(args, "t2mgpt_vq")
            info["vq"] = record_model(vq_rec, "t2mgpt_vq")
        else:
            vq_rec = rec
        vq = vq_model(vq_rec).to(device)
        mean, std = shard_set_stats(_workspace_record(args, "hml263_shard_set"))
    else:
        raise InputError(f"eval: {args.checkpoint}: no such checkpoint file, and not a T2M-GPT stage {STAGES}")
    models.update(vq=vq, mean=np.asarray(mean, np.float64), std=np.asarray(std, np.float64))
    return ("generation" if "gpt" in models else "reconstruction"), models, info


def resolve_evaluator(args: argparse.Namespace, mean: np.ndarray, std: np.ndarray) -> Any:
    """The official evaluator (``--official-evaluator`` + ``--glove``) or ours (file or stage)."""
    if args.official_evaluator or args.glove:
        from stages.evaluation.t2m_official import OfficialEvaluatorError, load_official

        if not (args.official_evaluator and args.glove):
            raise InputError("eval: --official-evaluator and --glove go together (finest.tar + the GloVe folder)")
        try:
            ev = load_official(args.official_evaluator, args.glove, mean=mean, std=std, meta=args.official_meta,
                               stats_name="the VQ-VAE's statistics", device=args.device)
        except OfficialEvaluatorError as exc:
            raise InputError(f"eval: {exc}") from None
        ev.info["source"] = {"file": str(args.official_evaluator), "glove": str(args.glove)}
        return ev
    from stages.evaluation.t2m_evaluator import evaluator_from_record

    name = args.evaluator or "t2m_evaluator"
    path = Path(name)
    if path.is_file():
        from stages.cli.eval_inputs import read_record_file

        record, source = read_record_file(path, "an evaluator record"), {"file": name}
    else:
        record, source = _workspace_record(args, name, "--evaluator"), {"stage": name}
    try:
        ev = evaluator_from_record(record, where=name, device=args.device)
    except ValueError as exc:
        raise InputError(f"eval: --evaluator {exc}") from None
    if getattr(args, "save_evaluator", None):
        from pipeline.codec import encode

        Path(args.save_evaluator).parent.mkdir(parents=True, exist_ok=True)
        Path(args.save_evaluator).write_bytes(encode(record)[0])
    ev.info["source"] = source
    return ev


def protocol_params(args: argparse.Namespace):
    from stages.evaluation.t2m_protocol import ProtocolParams

    return ProtocolParams(repeats=int(args.seeds), split=args.split or "test", batch_size=int(args.batch_size),
                          min_length=int(args.min_length), max_length=int(args.max_length),
                          diversity_times=int(args.diversity_pairs or 300), mm_texts=int(args.mm_texts),
                          mm_generations=int(args.mm_generations), mm_pairs=int(args.multimodality_pairs or 10),
                          categorical=not args.greedy)


def evaluate_t2m(args: argparse.Namespace) -> dict:
    """The metrics JSON (a plain dict) of a T2M-GPT checkpoint; the caller writes it."""
    import torch

    from stages.cli.eval_inputs import resolve_dataset
    from stages.steps.action_evaluation import to_json
    from stages.evaluation.t2m_protocol import load_items
    from stages.steps.t2m_evaluation import _too_few, run_protocol

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("eval: --device cuda but torch.cuda.is_available() is False")
    p = protocol_params(args)
    mode, models, model_info = resolve_models(args)
    evaluator = resolve_evaluator(args, models["mean"], models["std"])
    with tempfile.TemporaryDirectory(prefix="motionpipe_t2m_eval_") as tmp:
        ns = argparse.Namespace(**{**vars(args), "dataset": args.dataset or "hml263"})
        folder, source = resolve_dataset(ns, Path(tmp))
        try:
            items = load_items(folder, p.split, min_length=p.min_length, max_length=p.max_length)
        except ValueError as exc:
            raise InputError(f"eval: --dataset {ns.dataset}: {exc}") from None
        reason = _too_few(items, p, "--batch-size")
        if reason:
            raise InputError(f"eval: --dataset {ns.dataset}: {reason}")
        from stages.shards.format import ShardSet

        view = ShardSet(folder).manifest["dataset"].get("view")
        try:
            out = run_protocol(mode, items, evaluator, models, p, device=args.device,
                               dataset={"view": view, "source": source}, text_encoder_weights=args.text_encoder_weights)
        except ValueError as exc:
            raise InputError(f"eval {args.checkpoint}: {exc}") from None
    out["model"] = model_info
    return to_json(out)
