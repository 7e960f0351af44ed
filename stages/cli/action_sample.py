"""``motionpipe sample umcvae`` and ``motionpipe sample dsag``: joints from a trained model.

Checkpoints come from files written by ``motionpipe train umcvae|dsag`` (``--checkpoint``) or from a
workspace stage of ``train_umcvae`` / ``train_dsag`` (``--stage``, default ``umcvae_humanact12`` /
``dsag_ntu``). ``--action`` is the class id in the training view's label space, or the class's name
(looked up in the view's samples).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from stages.cli import InputError

_DEFAULT_STAGE = {"umcvae": "umcvae_humanact12", "dsag": "dsag_ntu"}


def _checkpoint(args: argparse.Namespace, tmp: Path) -> Path:
    """The checkpoint file to sample from: ``--checkpoint``, or the workspace stage's record re-saved."""
    if args.checkpoint:
        if not Path(args.checkpoint).is_file():
            raise InputError(f"{args.checkpoint}: no such checkpoint")
        return Path(args.checkpoint)
    from pipeline.workspace import Workspace

    stage = args.stage or _DEFAULT_STAGE[args.model]
    ws = Workspace.open(args.workspace)
    outputs = ws.read_outputs(stage)
    if "*" not in outputs:
        note = ws.stage_note(stage)
        if note:
            raise InputError(f"stage {stage!r} trained nothing: {note}")
        raise InputError(f"no trained model in stage {stage!r} of this workspace: run its DAG first "
                         f"(or pass --checkpoint)")
    record = outputs["*"]
    meta = record["meta"]
    if meta.get("skipped"):
        raise InputError(f"stage {stage!r} trained nothing: {meta['skipped']}")
    from stages.training.records import checkpoint_from_record

    return checkpoint_from_record(record, tmp / "model.pt")


def _save(target: Path, arrays: dict[str, np.ndarray]) -> list[str]:
    target.parent.mkdir(parents=True, exist_ok=True)
    stem = target.with_suffix("") if target.suffix == ".npy" else target
    written = []
    for name, array in arrays.items():
        path = target if name == "joints" else Path(f"{stem}.{name}.npy")
        tmp = path.with_name(f".{path.name}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(array))
        os.replace(tmp, path)
        written.append(str(path))
    return written


_VIEW_OF_STAGE = {"umcvae_humanact12": "actor_humanact12", "umcvae_uestc": "actor_uestc",
                  "umcvae_babel": "actor_babel", "dsag_ntu": "dsag", "dsag_humanact12": "dsag_ha12"}


def _label_names(args: argparse.Namespace) -> dict[str, int]:
    """Class name (lower case) -> id in the training view's label space, from the view's samples."""
    from pipeline.workspace import Workspace

    stage = args.stage or _DEFAULT_STAGE[args.model]
    view = _VIEW_OF_STAGE.get(stage)
    if view is None:
        return {}
    names: dict[str, int] = {}
    for sample in Workspace.open(args.workspace).read_outputs(f"{view}_samples").values():
        meta = sample["meta"]
        if "action" in meta and meta.get("dataset", meta.get("source")) == "ntu":  # DSAG layout of NTU
            from stages.readers.ntu_naming import class_name

            names[class_name(int(meta["action"])).lower()] = int(meta["y"])
        space = meta.get("label_space")
        if isinstance(space, dict):  # the Xpose DSAG layout: {"dataset": "humanact12", "space": "coarse1", ...}
            from stages.xpose.selection import clip_label_space

            space = clip_label_space(space)
        for label in meta.get("labels") or []:
            if label.get("space") == space:
                names[str(label["name"]).lower()] = int(meta["y"])
    return names


def _dsag_label_space(args: argparse.Namespace, path: Path) -> dict | None:
    """The label space a DSAG model was trained in: the checkpoint's (``motionpipe train dsag``
    stores it), else that of the training view's samples (a workspace stage's record)."""
    import json

    from stages.training.dsag import load_dsag_checkpoint

    stored = load_dsag_checkpoint(path).get("label_space")
    if stored is not None:
        return json.loads(stored) if isinstance(stored, str) else stored
    view = None if args.checkpoint else _VIEW_OF_STAGE.get(args.stage or _DEFAULT_STAGE["dsag"])
    if view is None:
        return None
    from pipeline.workspace import Workspace

    samples = Workspace.open(args.workspace).read_outputs(f"{view}_samples")
    return next((samples[c]["meta"].get("label_space") for c in samples), None)


def resolve_action(args: argparse.Namespace) -> int:
    """``--action`` as a class id, or a class name looked up in the training view's samples."""
    text = str(args.action).strip()
    if text.lstrip("-").isdigit():
        return int(text)
    if args.checkpoint:
        raise InputError(f"sample {args.model}: with --checkpoint, --action must be a class id, not {text!r}")
    names = _label_names(args)
    if text.lower() not in names:
        known = ", ".join(sorted(names)[:20]) or "none found"
        raise InputError(f"sample {args.model}: no class named {text!r} in the training view (known: {known})")
    return names[text.lower()]


def cmd_sample_action(args: argparse.Namespace) -> int:
    if args.action is None:
        raise InputError(f"sample {args.model}: --action ID_OR_NAME is required")
    args.action = resolve_action(args)
    with tempfile.TemporaryDirectory(prefix=f"sample_{args.model}_") as tmp:
        path = _checkpoint(args, Path(tmp))
        try:
            if args.model == "umcvae":
                from stages.training.umcvae import sample_umcvae

                interpolate = tuple(args.interpolate) if args.interpolate else None
                weights = tuple(args.weights) if args.weights else ((0.5, 0.5) if interpolate else None)
                outputs, joints = sample_umcvae(path, args.action, interpolate=interpolate, weights=weights,
                                                seed=args.seed, num=1, with_joints=True)
                arrays = {"joints": joints[0], "actor": outputs[0]}
            else:
                from stages.training.dsag import class_index, sample_dsag

                index = class_index(args.action, _dsag_label_space(args, path))  # ntu1 / coarse1: id - 1
                out = sample_dsag(path, index, persons=args.persons, seed=args.seed, num=1)
                n = int(np.asarray(out["length"]).reshape(-1)[0])
                arrays = {"joints": np.asarray(out["joints"])[0][:n], "rot6d": np.asarray(out["rot6d"])[0][:n],
                          "root": np.asarray(out["root"])[0][:n]}
        except (ValueError, KeyError) as exc:
            raise InputError(f"sample {args.model}: {exc}") from None
    written = _save(Path(args.output), arrays)
    print(f"{args.model} action {args.action}: joints {tuple(arrays['joints'].shape)}; " + ", ".join(written))
    return 0


def add_arguments(p: Any) -> None:
    """The ``sample`` options of the action-conditioned models."""
    p.add_argument("--action", metavar="ID_OR_NAME",
                   help="umcvae, dsag: the class id in the training view's label space, or its name (e.g. walk)")
    p.add_argument("--interpolate", type=int, nargs=2, metavar=("A", "B"),
                   help="umcvae: mix two FiLM bank rows of the class")
    p.add_argument("--weights", type=float, nargs=2, metavar=("WA", "WB"), help="umcvae: weights of A and B")
    p.add_argument("--persons", type=int, choices=[1, 2], default=2, help="dsag: persons to generate")
    p.add_argument("--checkpoint", metavar="CKPT", help="umcvae, dsag: a checkpoint from 'motionpipe train'")
    p.add_argument("--stage", help="umcvae, dsag: the workspace's training stage (default umcvae_humanact12 / dsag_ntu)")
