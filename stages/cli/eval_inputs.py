"""What ``motionpipe eval`` reads: a model checkpoint (a file or a workspace training stage), the
dataset (a shard view or folder), the evaluator, the protocol settings; and how it writes JSON.
Shared by ``stages/cli/evaluation.py`` and ``stages/cli/t2m_evaluation.py``."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from stages.cli import InputError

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


def stage_record(args: argparse.Namespace, stage: str, what: str, hint: str, file_too: bool = True) -> dict:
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
        from stages.steps.action_evaluation import to_json

        return kind, target, {"kind": kind, "file": str(args.checkpoint), "digest": _sha256_file(target),
                              "digest_of": "the checkpoint file's bytes", "preset": ckpt.get("preset"),
                              "step": ckpt.get("step"), "config": to_json(ckpt.get("config"))}
    record = stage_record(args, args.checkpoint, "MODEL_CHECKPOINT",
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
    from stages.training.records import checkpoint_from_record
    from stages.steps.action_evaluation import model_info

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
    from stages.training.records import materialise

    hint = f"run the DAG that builds the {name!r} view first, or pass a shard folder"
    shards = _workspace(args).read_outputs(f"{name}_shards")
    shard_set = stage_record(args, f"{name}_shard_set", f"--dataset {name}:", hint, file_too=False)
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
        record = stage_record(args, name, "--evaluator", f"run 'motionpipe run --dag {dag}' first, or pass a "
                                                          "recognizer file written by --save-evaluator")
        source = {"stage": name}
    if record["meta"].get("skipped"):
        raise InputError(f"eval: evaluator {name!r} trained nothing: {record['meta']['skipped']}")
    return record, source


def protocol_params(args: argparse.Namespace):
    """:class:`ActionEvalParams` with the command line's overrides."""
    import dataclasses

    from stages.steps.action_evaluation import ActionEvalParams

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


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
