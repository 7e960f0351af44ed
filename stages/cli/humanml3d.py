"""HumanML3D commands of the ``motionpipe`` CLI: ``features hml263|recover`` on single files,
``export hml3d`` (the HumanML3D folder layout from a workspace) and ``validate hml3d``; the command
table of ``stages.cli`` registers their ``*_arguments`` and ``cmd_*`` functions."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from stages.cli import InputError
from stages.cli.datasets import load_npy


def cmd_features(args: argparse.Namespace) -> int:
    import numpy as np

    from stages.features.hml263 import hml263_features, recover_from_ric

    path, out = Path(args.input), Path(args.output)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    arr = load_npy(path)
    try:
        if args.kind == "hml263":
            if arr.ndim != 3 or arr.shape[1:] != (22, 3):
                raise InputError(f"{path}: expected joints (T, 22, 3) in the HumanML3D joints/ frame, got {arr.shape}")
            result = hml263_features(arr.astype(np.float64), mode="fixed" if args.fixed else "compat")
        else:
            if arr.ndim != 2 or arr.shape[1] != 263:
                raise InputError(f"{path}: expected features (T, 263), got {arr.shape}")
            result = recover_from_ric(arr.astype(np.float32), 22)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, np.ascontiguousarray(result, dtype=np.float32), allow_pickle=False)
    print(f"{out}: {tuple(result.shape)} float32")
    return 0


def export_clips(ws: Any) -> tuple[list[dict], Any, Any, dict[str, list[str]]]:
    """What ``export hml3d`` writes, read from the workspace's current outputs."""
    from pipeline.stage import GLOBAL_UNIT

    features = ws.read_outputs("hml_features")
    texts = ws.read_outputs("humanml3d_joints")
    stats = ws.read_outputs("hml_stats")
    if not features or GLOBAL_UNIT not in stats:
        note = ws.stage_note("hml_stats")
        if note:
            raise InputError(f"no HumanML3D features in this workspace: hml_stats had {note}")
        raise InputError("no HumanML3D features in this workspace yet: run 'motionpipe run --dag humanml3d' first")
    clips, splits = [], {"train": [], "val": [], "test": []}
    for clip_id in features:
        value = features[clip_id]
        meta = texts[clip_id]["meta"] if clip_id in texts else {}
        source_meta = meta.get("source_meta", {})
        clips.append({"id": clip_id, "features": value["features"], "joints": value["joints"],
                      "captions": meta.get("captions") or [], "tokens": source_meta.get("tokens")})
        if source_meta.get("split") in splits:
            splits[source_meta["split"]].append(clip_id)
    return clips, stats[GLOBAL_UNIT]["mean"], stats[GLOBAL_UNIT]["std"], splits


def cmd_export(args: argparse.Namespace) -> int:
    from pipeline.workspace import Workspace
    from stages.export.hml3d import write_hml3d

    ws = Workspace.open(args.workspace)
    if args.layout == "dsag-h5":
        return _export_dsag_h5(ws, args)
    if args.layout in ("shards", "actor-pkl"):
        return _export_view(ws, args)
    clips, mean, std, splits = export_clips(ws)
    unsplit = len(clips) - sum(len(v) for v in splits.values())
    try:
        summary = write_hml3d(Path(args.out), clips, mean, std, splits, overwrite=args.overwrite)
    except (FileExistsError, ValueError) as exc:
        raise InputError(str(exc)) from None
    print(f"{args.out}: " + ", ".join(f"{k}={v}" for k, v in summary.items() if not isinstance(v, (list, dict))))
    if unsplit:
        print(f"warning: {unsplit} clip(s) have no split (configure [sources.hml_splits_files]); "
              f"they are in no split file")
    return 0


def _export_dsag_h5(ws, args: argparse.Namespace) -> int:
    from stages.export.dsag_h5 import dsag_outputs, write_dsag_h5

    try:
        summary = write_dsag_h5(Path(args.out), dsag_outputs(ws, args.dag or "ntu_xpose"), overwrite=args.overwrite)
    except (FileExistsError, ValueError) as exc:
        raise InputError(str(exc)) from None
    print(f"{args.out}: train={summary['train']} test={summary['test']} keys={summary['keys']}")
    if summary.get("warning"):
        print(f"warning: {summary['warning']}")
    return 0


def export_views(layout: str) -> list[str]:
    """The views ``export <layout>`` can write: every view for shards; for actor-pkl those with
    ``poses`` and ``joints3d`` (dags/views.py)."""
    from dags.views import VIEWS

    return sorted(name for name, view in VIEWS.items()
                  if layout == "shards" or {"poses", "joints3d"} <= set(view.tensors))


def _export_view(ws, args: argparse.Namespace) -> int:
    from dags.views import VIEW_DAGS
    from stages.export.shard_set import export_actor_pickle, export_shards

    valid = export_views(args.layout)
    if not args.view:
        raise InputError(f"export {args.layout}: --view is required ({', '.join(valid)})")
    if args.view not in valid:
        raise InputError(f"export {args.layout}: --view {args.view!r} is not a view it can write "
                         f"(valid: {', '.join(valid)})")
    try:
        if args.layout == "shards":
            summary = export_shards(ws, args.view, Path(args.out), overwrite=args.overwrite)
            print(f"{args.out}: " + ", ".join(f"{s}: {n} samples in {summary['splits'][s]} shard(s)"
                                              for s, n in sorted(summary["samples"].items())))
        else:
            summary = export_actor_pickle(ws, args.view, Path(args.out), split=args.split, source=args.source,
                                          overwrite=args.overwrite, dag=VIEW_DAGS.get(args.view))
            print(f"{args.out}: {summary['clips']} clips")
    except (FileExistsError, ValueError) as exc:
        raise InputError(str(exc)) from None
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from stages.export.hml3d import format_problems, validate_hml3d

    folder = Path(args.dir)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    problems = validate_hml3d(folder)
    if problems:
        print(format_problems(problems))
        print(f"{folder}: {len(problems)} problem(s)")
        return 1
    print(f"{folder}: valid HumanML3D layout")
    return 0


def features_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=["hml263", "recover"],
                   help="hml263: (T,22,3) joints -> (T-1,263); recover: (T,263) -> (T,22,3) (recover_from_ric)")
    p.add_argument("input", metavar="IN.npy")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npy")
    p.add_argument("--fixed", action="store_true", help="hml263: correct the reference's quirks (docs/features.md)")


def export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("layout", choices=["hml3d", "dsag-h5", "shards", "actor-pkl"],
                   help="hml3d: HumanML3D's new_joints/, new_joint_vecs/, texts/, ...; dsag-h5: DSAG's training "
                        "h5 file; shards: a view's tar shards + shards.json; actor-pkl: ACTOR's pickle of a view")
    p.add_argument("--out", required=True, metavar="DIR_OR_FILE")
    p.add_argument("--dag", choices=["ntu_xpose", "humanact12_xpose"], help="dsag-h5: which Xpose DAG (default ntu_xpose)")
    p.add_argument("--view", help="shards: the dataset view (dags/views.py: hml263, actor, actor_humanact12, "
                                  "actor_uestc, actor_babel, dsag, dsag_ha12, t2m_codes); actor-pkl: an actor view "
                                  "(actor, actor_humanact12, actor_uestc, actor_babel)")
    p.add_argument("--split", help="actor-pkl: one split only")
    p.add_argument("--source", help="actor-pkl: the one dataset to write, required when the view holds several "
                                    "(--view actor: humanact12_actor or uestc)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous export in DIR")


def validate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("layout", choices=["hml3d"])
    p.add_argument("dir", metavar="DIR")
