"""``motionpipe eval MODEL_CHECKPOINT [--dataset VIEW|DIR] [--seeds 20] -o metrics.json``.

MODEL_CHECKPOINT is a checkpoint file from ``motionpipe train ...`` or the name of a workspace
training stage (``umcvae_humanact12``, ``dsag_ntu``, ``t2mgpt_gpt``, ...). UM-CVAE and DSAG run the
action-conditioned protocol (``stages/evaluation/action_protocol.py``) against a shard view of the
workspace (``--dataset actor_humanact12``) or an exported shard folder, with a recognizer stage or
file (``--evaluator``; default: the view's recognizer stage). T2M-GPT checkpoints go to
``stages/cli/t2m_evaluation.py``. The JSON (sorted keys, indent 2, written atomically) records every
setting; the same inputs give the same bytes.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from stages.cli import InputError
from stages.cli.eval_inputs import (T2M_KINDS, protocol_params, resolve_dataset, resolve_evaluator, resolve_model,
                                    write_bytes, write_json)

def evaluate_action(args: argparse.Namespace, checkpoint: Path, model: dict, tmp: Path) -> tuple[dict, bytes]:
    """The metrics JSON and the length plot of a UM-CVAE / DSAG checkpoint."""
    from stages.evaluation.action_protocol import EvaluationError, run_protocol
    from stages.steps.action_evaluation import to_json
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

        write_bytes(Path(args.save_evaluator), encode(record)[0])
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
                from stages.cli import t2m_evaluation as t2m_cli
            except ImportError as exc:
                raise InputError(f"eval: {kind} checkpoints need stages/cli/t2m_evaluation.py, which is not "
                                 f"available ({exc})") from None
            out, png = t2m_cli.evaluate_t2m(args), None
        else:
            out, png = evaluate_action(args, checkpoint, model, Path(tmp))
    write_json(Path(args.output), out)
    written = [args.output]
    if args.length_plot and png is not None:
        write_bytes(Path(args.length_plot), png)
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
        from stages.cli import t2m_evaluation as t2m_cli
    except ImportError:
        t2m_cli = None
    if t2m_cli is not None:
        t2m_cli.add_t2m_arguments(p.add_argument_group("text-to-motion (t2mgpt_vq, t2mgpt_gpt)"))
