"""``motionpipe eval MODEL_CHECKPOINT [--dataset VIEW|DIR] [--seeds 20] -o metrics.json``.

MODEL_CHECKPOINT is a checkpoint file from ``motionpipe train ...`` or the name of a workspace
training stage (``umcvae_humanact12``, ``dsag_ntu``, ``t2mgpt_gpt``, ...). UM-CVAE and DSAG run the
action-conditioned protocol (``stages/evaluation/action_protocol.py``) against a shard view of the
workspace (``--dataset actor_humanact12``) or an exported shard folder, with a recognizer stage or
file (``--evaluator``; default: the view's recognizer stage). T2M-GPT checkpoints go to
``stages/evaluation/t2m_cli.py``. The JSON (sorted keys, indent 2, written atomically) records every
setting; the same inputs give the same bytes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from stages.commands import InputError

# the training stages of train_umcvae / train_dsag -> their view; view -> its recognizer stage
VIEW_OF_STAGE = {"umcvae_humanact12": "actor_humanact12", "umcvae_uestc": "actor_uestc",
                 "umcvae_babel": "actor_babel", "dsag_ntu": "dsag", "dsag_humanact12": "dsag_ha12"}
RECOGNIZER_OF_VIEW = {"actor_humanact12": "recognizer_humanact12", "actor_uestc": "recognizer_uestc",
                      "actor_babel": "recognizer_babel", "dsag": "recognizer_ntu", "dsag_ha12": "recognizer_ha12"}
DAG_OF_KIND = {"umcvae": "train_umcvae", "dsag": "train_dsag"}
T2M_KINDS = ("t2mgpt_vq", "t2mgpt_gpt")


def _workspace(args: argparse.Namespace) -> Any:
    from pipeline.errors import MotionpipeError
    from pipeline.workspace import Workspace

    try:
        return Workspace.open(args.workspace)
    except MotionpipeError as exc:
        raise InputError(f"eval: no workspace to read stages from ({exc}); pass files/folders instead") from None


def _stage_record(args: argparse.Namespace, stage: str, what: str, hint: str, file_too: bool = True) -> dict:
    """The single output of a workspace's global stage, or an ``InputError`` saying what to run."""
    from pipeline.errors import MotionpipeError

    try:
        ws = _workspace(args)
        outputs = ws.read_outputs(stage)
        record = outputs["*"] if "*" in outputs else None
    except MotionpipeError as exc:
        raise InputError(f"eval: {what} {stage!r}: {exc}") from None
    note = ws.stage_note(stage) if record is None else ""
    if note:
        raise InputError(f"eval: {what} {stage!r}: {note}")
    if record is None:
        raise InputError(f"eval: {what} {stage!r}: {'no such file, and ' if file_too else ''}no output of a "
                         f"stage {stage!r} in this workspace ({hint})")
    return record


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resolve_model(args: argparse.Namespace, tmp: Path) -> tuple[str, Path | None, dict]:
    """(kind, checkpoint file or None for T2M-GPT, the ``model`` part of the JSON)."""
    target = Path(args.checkpoint)
    if target.is_file():
        from stages.training.checkpoint import load_checkpoint

        try:
            ckpt = load_checkpoint(target)
        except ValueError as exc:
            raise InputError(f"eval: {exc}") from None
        kind = str(ckpt["kind"]).replace("-", "_")
        from stages.evaluation.eval_stages import to_json

        return kind, target, {"kind": kind, "file": str(args.checkpoint), "digest": _sha256_file(target),
                              "digest_of": "the checkpoint file's bytes", "preset": ckpt.get("preset"),
                              "step": ckpt.get("step"), "config": to_json(ckpt.get("config"))}
    record = _stage_record(args, args.checkpoint, "MODEL_CHECKPOINT",
                           "run 'motionpipe run --dag train_umcvae' (or train_dsag / train_t2mgpt) first, or "
                           "pass a checkpoint file from 'motionpipe train'")
    meta = record.get("meta", {})
    kind = str(meta.get("kind", "")).replace("-", "_")
    if meta.get("skipped"):
        raise InputError(f"eval: stage {args.checkpoint!r} trained nothing: {meta['skipped']}")
    if kind in T2M_KINDS:
        return kind, None, {"kind": kind, "stage": args.checkpoint}
    if kind not in DAG_OF_KIND:
        raise InputError(f"eval: stage {args.checkpoint!r} holds a {kind or 'non-model'} record, "
                         "not a model checkpoint")
    from stages.action_sample import checkpoint_from_record
    from stages.evaluation.eval_stages import model_info

    return kind, checkpoint_from_record(record, tmp / "model.pt"), {
        **model_info(record, stage=args.checkpoint), "digest_of": "the stage record's weight bytes"}


def resolve_dataset(args: argparse.Namespace, tmp: Path) -> tuple[Path, dict]:
    """(a shard folder, the ``dataset.source`` entry): ``--dataset`` a folder or a workspace view."""
    name = args.dataset or VIEW_OF_STAGE.get(args.checkpoint)
    if name is None:
        raise InputError("eval: pass --dataset VIEW (a shard view of the workspace, e.g. actor_humanact12) or a "
                         "shard folder from 'motionpipe export shards'")
    folder = Path(name)
    if (folder / "shards.json").is_file():
        return folder, {"folder": str(name)}
    if folder.exists():
        raise InputError(f"eval: {name}: not a shard folder (no shards.json); export one with "
                         "'motionpipe export shards --view VIEW --out DIR'")
    from stages.train_stages import materialise

    hint = f"run the DAG that builds the {name!r} view first, or pass a shard folder"
    shards = _workspace(args).read_outputs(f"{name}_shards")
    shard_set = _stage_record(args, f"{name}_shard_set", f"--dataset {name}:", hint, file_too=False)
    if not len(shards):
        raise InputError(f"eval: --dataset {name!r}: the workspace has no {name}_shards outputs ({hint})")
    return materialise(dict(shards.items()), shard_set, tmp / "shards"), {"stage": f"{name}_shards"}


def read_record_file(path: Path, what: str) -> dict:
    """A checkpoint record saved as a file (``--save-evaluator``, the engine's record encoding);
    ``InputError`` naming the file when it is not ``what``."""
    from pipeline.codec import decode

    try:
        record = decode(path.read_bytes())
    except ValueError as exc:
        raise InputError(f"eval: --evaluator {path}: not {what} ({exc})") from None
    if not isinstance(record, dict) or "weights" not in record or "meta" not in record:
        raise InputError(f"eval: --evaluator {path}: not {what} (no weights/meta)")
    return record


def resolve_evaluator(args: argparse.Namespace, view: str) -> tuple[dict, dict]:
    """(the recognizer record, the ``evaluator`` source entry): ``--evaluator`` a file holding a
    record (``--save-evaluator`` writes one) or a stage; default the view's recognizer stage."""
    name = args.evaluator or RECOGNIZER_OF_VIEW.get(view)
    if name is None:
        raise InputError(f"eval: no default recognizer for view {view!r}; pass --evaluator STAGE_OR_FILE")
    path = Path(name)
    if path.is_file():
        record, source = read_record_file(path, "a recognizer record"), {"file": str(name)}
    else:
        dag = "train_dsag" if view.startswith("dsag") else "train_umcvae"
        record = _stage_record(args, name, "--evaluator", f"run 'motionpipe run --dag {dag}' first, or pass a "
                                                          "recognizer file written by --save-evaluator")
        source = {"stage": name}
    if record["meta"].get("skipped"):
        raise InputError(f"eval: evaluator {name!r} trained nothing: {record['meta']['skipped']}")
    return record, source


def protocol_params(args: argparse.Namespace):
    """:class:`ActionEvalParams` with the command line's overrides."""
    import dataclasses

    from stages.evaluation.eval_stages import ActionEvalParams

    over = {k: getattr(args, k) for k in ("seeds", "per_class", "num_seq_max", "split", "mmd_per_class",
                                          "frames", "normalise", "diversity_pairs", "multimodality_pairs")
            if getattr(args, k, None) is not None}
    return dataclasses.replace(ActionEvalParams(), **over)


def write_json(path: Path, value: Any) -> None:
    """``json.dumps(value, sort_keys=True, indent=2)`` written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(value, sort_keys=True, indent=2) + "\n")
    os.replace(tmp, path)


def _write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def evaluate_action(args: argparse.Namespace, checkpoint: Path, model: dict, tmp: Path) -> tuple[dict, bytes]:
    """The metrics JSON and the length plot of a UM-CVAE / DSAG checkpoint."""
    from stages.evaluation.action_protocol import EvaluationError, run_protocol
    from stages.evaluation.eval_stages import to_json
    from stages.evaluation.lengths import length_plot_png
    from stages.shards.format import ShardError, ShardSet

    folder, source = resolve_dataset(args, tmp)
    try:
        view = str(ShardSet(folder).manifest["dataset"].get("view", ""))
    except ShardError as exc:
        raise InputError(f"eval: --dataset {args.dataset}: {exc}") from None
    record, evaluator = resolve_evaluator(args, view)
    if args.save_evaluator:
        from pipeline.codec import encode

        _write_bytes(Path(args.save_evaluator), encode(record)[0])
    try:
        out = run_protocol(checkpoint, record, folder, protocol_params(args))
    except (EvaluationError, ValueError) as exc:
        raise InputError(f"eval {args.checkpoint}: {exc}") from None
    out["model"] = model
    out["dataset"]["source"] = source
    out["evaluator"].update(evaluator)
    png = length_plot_png(out["length_analysis"], f"{Path(args.checkpoint).name} on {view}: mean length per class")
    return to_json(out), png


def cmd_eval(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="motionpipe_eval_") as tmp:
        kind, checkpoint, model = resolve_model(args, Path(tmp))
        if kind in T2M_KINDS:
            try:
                from stages.evaluation import t2m_cli
            except ImportError as exc:
                raise InputError(f"eval: {kind} checkpoints need stages/evaluation/t2m_cli.py, which is not "
                                 f"available ({exc})") from None
            out, png = t2m_cli.evaluate_t2m(args), None
        else:
            out, png = evaluate_action(args, checkpoint, model, Path(tmp))
    write_json(Path(args.output), out)
    written = [args.output]
    if args.length_plot and png is not None:
        _write_bytes(Path(args.length_plot), png)
        written.append(args.length_plot)
    metrics = out.get("metrics", {})
    parts = [f"{k} {metrics[k]['mean']:.4g}" for k in ("accuracy", "fid", "diversity", "multimodality")
             if isinstance(metrics.get(k), dict) and "mean" in metrics[k]]
    print(f"{args.checkpoint}: " + (", ".join(parts) + "; " if parts else "") + "wrote " + ", ".join(written))
    return 0


def eval_arguments(p: argparse.ArgumentParser) -> None:
    """``motionpipe eval`` (T2M-GPT options from ``t2m_cli`` when it is present)."""
    p.add_argument("checkpoint", metavar="MODEL_CHECKPOINT",
                   help="a checkpoint file from 'motionpipe train', or a workspace training stage (umcvae_humanact12)")
    p.add_argument("-o", "--output", required=True, metavar="METRICS.json")
    p.add_argument("--dataset", metavar="VIEW_OR_DIR",
                   help="a shard view of the workspace (default: the stage's view) or a shard folder")
    p.add_argument("--evaluator", metavar="STAGE_OR_FILE",
                   help="umcvae, dsag: a recognizer stage (default: the view's, e.g. recognizer_humanact12) or a "
                        "file written by --save-evaluator")
    p.add_argument("--save-evaluator", metavar="FILE", help="also write the recognizer record used to FILE")
    p.add_argument("--seeds", type=int, default=20, help="repetitions, seeds 0..N-1 (default 20, as ACTOR)")
    p.add_argument("--length-plot", metavar="FILE.png", help="umcvae, dsag: write the length-analysis plot")
    p.add_argument("--per-class", type=int, metavar="N",
                   help="generated motions per class (default: as many as the real set's clips of the class)")
    p.add_argument("--num-seq-max", type=int, metavar="N", help="cap on the real set (default 3000, as ACTOR)")
    p.add_argument("--split", help="the real set's split (default train: GT = the training set, as ACTOR)")
    p.add_argument("--diversity-pairs", type=int, metavar="N", help="default 200")
    p.add_argument("--multimodality-pairs", type=int, metavar="N", help="same-class pairs per class (default 20)")
    p.add_argument("--mmd-per-class", type=int, metavar="N", help="MMD: clips per class (default: all, equalised)")
    p.add_argument("--frames", type=int, metavar="T", help="MMD: frame count (default: the common length)")
    p.add_argument("--normalise", choices=["none", "root_relative", "first_frame_root"],
                   help="MMD coordinate normalisation (default none; both sets start at the origin anyway)")
    try:
        from stages.evaluation import t2m_cli
    except ImportError:
        t2m_cli = None
    if t2m_cli is not None:
        t2m_cli.add_t2m_arguments(p.add_argument_group("text-to-motion (t2mgpt_vq, t2mgpt_gpt)"))
