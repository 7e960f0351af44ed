"""``motionpipe``: the command line. Imports stay lazy so ``--help`` is instant."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from .errors import MotionpipeError


def _workspace(args: argparse.Namespace) -> Any:
    from .workspace import Workspace

    return Workspace.open(args.workspace)


def _print_json(value: Any) -> None:
    print(json.dumps(value, indent=2, sort_keys=True))


# -- commands --------------------------------------------------------------------------------
def cmd_init(args: argparse.Namespace) -> int:
    from .scaffold import init_workspace

    example = "all" if args.synthetic else ("demo" if args.demo else args.example)
    options = {"clips": args.clips} if args.clips is not None else {}
    if options and not example:
        raise MotionpipeError("init: --clips needs --synthetic or --example")
    path = init_workspace(Path(args.dir), example=example, force=args.force, **options)
    print(f"workspace ready: {path}")
    print(f"next: motionpipe -C {args.dir} run")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from .worker import pin_thread_environment

    pin_thread_environment()  # before any stage module loads numpy: serial runs match process runs
    from .progress import make_reporter
    from .runner import RunOptions, run_workspace

    ws = _workspace(args)
    keep_going = None if args.keep_going is None else args.keep_going
    options = RunOptions(dag=args.dag, stages=args.stage or [], clips=args.clips, executor=args.executor,
                         workers=args.workers, batch_size=args.batch_size, keep_going=keep_going,
                         retry_quarantined=args.retry_quarantined, wait=args.wait,
                         command=" ".join(["motionpipe", *sys.argv[1:]]) if sys.argv else "run")
    reporter = make_reporter(log_json=args.log_json, quiet=args.quiet)
    try:
        summary = run_workspace(ws, options, reporter)
    finally:
        reporter.close()
    totals = {"executed": summary.executed, "cached": sum(s.cached for s in summary.stages),
              "up to date": sum(s.fresh for s in summary.stages), "failed": len(summary.failures),
              "still quarantined": sum(s.quarantined for s in summary.stages),
              "blocked": sum(s.blocked for s in summary.stages)}
    if args.log_json:
        print(json.dumps({"event": "run_end", "run_id": summary.run_id, "ok": summary.ok, **totals},
                         sort_keys=True), file=sys.stderr)
    else:
        text = ", ".join(f"{v} {k}" for k, v in totals.items() if v) or "nothing to do"
        if summary.executed == 0 and summary.ok:
            text += " (no-op: everything is up to date)"
        print(f"run {summary.run_id}: {text}")
        for stage, unit, message in summary.failures[:20]:
            print(f"  FAILED {stage} {unit}: {message.splitlines()[0] if message else ''}")
        if len(summary.failures) > 20:
            print(f"  ... and {len(summary.failures) - 20} more")
        if summary.failures or any(s.quarantined for s in summary.stages):
            print("  see 'motionpipe quarantine list'; fixed inputs rerun by themselves, "
                  "or pass --retry-quarantined")
        if summary.stopped_by:
            print(f"  stopped: {summary.stopped_by}; nothing was quarantined for it, run again when it is back")
        if summary.aborted:
            print("  stopped at the first failure (--fail-fast)")
        for note, stages in _grouped_notes({s.stage: s.note for s in summary.stages if s.note}):
            print(f"  {note}: {', '.join(stages)}")
    return 0 if summary.ok else 1


def _grouped_notes(notes: dict[str, str]) -> list[tuple[str, list[str]]]:
    """(note, stages) for stages with the same note (e.g. nothing to do for the same reason)."""
    groups: dict[str, list[str]] = {}
    for stage, note in notes.items():
        groups.setdefault(note, []).append(stage)
    return sorted(groups.items())


def cmd_plan(args: argparse.Namespace) -> int:
    from .planner import not_configured
    from .workspace import plan_all

    ws = _workspace(args)
    dag = ws.load_dag(args.dag)
    plans = plan_all(ws, dag, args.stage or None, args.clips, args.retry_quarantined, args.dag)
    rows = [{"stage": p.stage.name, "clip": u.unit, "state": u.state, "reason": u.reason}
            for p in plans for u in p.units if u.state != "fresh"]
    rows += [{"stage": p.stage.name, "clip": unit, "state": "removed", "reason": "no longer produced upstream"
              if not p.idle else not_configured(p.idle)} for p in plans for unit in p.removed]
    rows += [{"stage": p.stage.name, "clip": "", "state": "idle", "reason": not_configured(p.idle)}
             for p in plans if p.idle]
    if args.json:
        _print_json(rows)
        return 0
    for p in plans:
        if p.idle:
            print(f"{p.stage.name}: {not_configured(p.idle)}" + (f", {len(p.removed)} removed" if p.removed else ""))
            continue
        counts: dict[str, int] = {"fresh": len(p.fresh_units)} if p.fresh_units else {}
        for u in p.units:
            counts[u.state] = counts.get(u.state, 0) + 1
        if p.removed:
            counts["removed"] = len(p.removed)
        text = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "no clips"
        print(f"{p.stage.name}: {text}" + (f" ({p.skipped})" if p.skipped else ""))
        shown = [r for r in rows if r["stage"] == p.stage.name]
        for r in shown[: args.limit]:
            print(f"  {r['state']:<11} {r['clip']}: {r['reason']}")
        if len(shown) > args.limit:
            print(f"  ... {len(shown) - args.limit} more (use --limit or --json)")
    stale = sum(1 for r in rows if r["state"] in ("stale", "missing"))
    print(f"{stale} to run" if stale else "everything is up to date")
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    from .upkeep import status

    info = status(_workspace(args))
    if args.json:
        _print_json(info)
        return 0
    print(f"store: {info['store']}")
    for st in info["stages"]:
        if st.get("note") and not (st["ok"] or st["quarantined"] or st["outputs"]):
            print(f"  {st['stage']:<24} {st['note']}")
            continue
        print(f"  {st['stage']:<24} {st['ok']:>7} ok  {st['quarantined']:>5} quarantined  {st['outputs']:>7} outputs"
              + (f"  ({st['note']})" if st.get("note") else ""))
    if info["last_run"]:
        r = info["last_run"]
        print(f"last run {r['run_id']} ({r['status']}): {r['executed']} executed, {r['cached']} cached, "
              f"{r['failed']} failed, started {r['started_utc']}")
    print(f"blobs: {info['blobs']} ({info['blob_bytes']} bytes)")
    return 0


def cmd_explain(args: argparse.Namespace) -> int:
    from .upkeep import explain

    tree = explain(_workspace(args), args.target, full=args.json)
    if args.json:
        _print_json(tree)
        return 0

    def show(node: dict[str, Any], depth: int) -> None:
        pad = "  " * depth
        if node["kind"] == "source":
            print(f"{pad}source {node['source']}: {node['rel']}  sha256 {node['digest'][:16]}")
        elif node["kind"] == "action":
            print(f"{pad}{node['stage']} [{node['unit']}] -> {node['clip']}  {node['digest'][:16]}  "
                  f"(v{node['version']}, key {node['key'][:12]})")
        else:
            print(f"{pad}{node['kind']} {node.get('digest', '')[:16]}")
        for child in node.get("inputs", []):
            label = f"{pad}  <- {child['port']}" + (f" [{child['clip']}]" if child.get("clip") else "")
            print(label)
            show(child["node"], depth + 2)
        if node.get("more_inputs"):
            print(f"{pad}  ... {node['more_inputs']} more inputs (use --json)")

    for root in tree["roots"]:
        show(root, 0)
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    """The verify extensions' checks (if any of them was asked for), then the engine's; the largest exit code."""
    codes = [c for c in (ext.run(args) for ext in getattr(args, "verify_extensions", ())) if c is not None]
    if codes and not _has_workspace(args):
        return max(codes)  # e.g. `verify --shards DIR` outside a workspace: only the extensions' checks
    return max([_verify_workspace(args), *codes])


def _has_workspace(args: argparse.Namespace) -> bool:
    """Whether ``-C`` (or the current folder) leads to a ``pipeline.toml``, as ``Workspace.open`` looks."""
    from .config import find_config

    where = Path(args.workspace) if args.workspace else Path.cwd()
    if where.is_file():
        return True
    try:
        find_config(where)
    except MotionpipeError:
        return False
    return True


def _verify_workspace(args: argparse.Namespace) -> int:
    from .upkeep import verify
    from .progress import make_reporter

    reporter = make_reporter(log_json=args.log_json, quiet=args.quiet)
    try:
        problems, checked = verify(_workspace(args), repair=args.repair, reporter=reporter)
    finally:
        reporter.close()
    for p in problems:
        print(p)
    print(f"verified {checked} blobs: " + ("all OK" if not problems else f"{len(problems)} problem(s)"))
    if not args.rebuild:
        return 1 if problems else 0
    from .rebuild import verify_rebuild

    ws = _workspace(args)
    report = verify_rebuild(ws, ws.load_dag(args.dag), per_stage=args.sample, stages=args.stage, spec=args.dag)
    for line in report.mismatches + report.failures:
        print(line)
    for name in report.skipped:
        print(f"skipped {name}: not up to date (run it first)")
    print(f"rebuilt {report.checked} units: " + ("identical bytes" if report.ok else
          f"{len(report.mismatches)} differ, {len(report.failures)} failed"))
    return 1 if problems or not report.ok else 0


def cmd_gc(args: argparse.Namespace) -> int:
    from .upkeep import gc, orphan_stages

    ws = _workspace(args)
    forget = tuple(args.forget_stage or ())
    removed, freed = gc(ws, dry_run=args.dry_run, forget=forget, grace=args.grace)
    verb = "would remove" if args.dry_run else "removed"
    print(f"{verb} {removed} unreferenced blobs ({freed} bytes)")
    left = {s: n for s, n in orphan_stages(ws).items() if s not in forget}
    if left:
        print(f"  kept: outputs of {len(left)} stage(s) the DAG no longer defines: "
              + ", ".join(f"{s} ({n})" for s, n in left.items())
              + "; 'motionpipe gc --forget-stage NAME' frees them")
    return 0


def cmd_quarantine(args: argparse.Namespace) -> int:
    from .upkeep import quarantine_list, quarantine_show

    ws = _workspace(args)
    if args.action == "list":
        rows = quarantine_list(ws)
        if args.json:
            _print_json(rows)
        elif not rows:
            print("no quarantined clips")
        for r in rows if not args.json else []:
            print(f"{r['stage']:<20} {r['clip']:<32} {r['error_type']}: {r['message'].splitlines()[0]}")
        return 0
    record = quarantine_show(ws, args.clip, args.stage)
    if args.json:
        _print_json(record)
        return 0
    for k in ("stage", "clip", "error_type", "message", "key", "run_id"):
        print(f"{k}: {record[k]}")
    print("inputs:")
    for port, clips in sorted(record["inputs"]["ports"].items()):
        for clip, digest in sorted(clips.items()):
            print(f"  {port} [{clip}]: {digest}")
    if record["traceback"]:
        print("traceback:\n" + record["traceback"])
    return 0


def cmd_notices(args: argparse.Namespace) -> int:
    ws = _workspace(args)
    m = ws.manifest(readonly=True)
    try:
        run_id, rows = m.notices(args.run, args.stage)
    finally:
        m.close()
    if args.json:
        _print_json({"run_id": run_id, "notices": [{"stage": s, "unit": u, "text": t} for s, u, t in rows]})
        return 0
    if not rows:
        print("no notices" + (f" in run {args.run}" if args.run is not None else ""))
        return 0
    print(f"run {run_id}: {len(rows)} notices")
    for stage, unit, text in rows:
        print(f"  {stage} {unit}: {text}")
    return 0


# -- parser -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="motionpipe", description="Incremental, reproducible 3D human-motion "
                                     "dataset pipelines (per-clip content-addressed DAG runs).")
    parser.add_argument("-C", "--workspace", metavar="DIR", help="workspace folder or pipeline.toml "
                        "(default: nearest pipeline.toml above the current folder)")
    parser.add_argument("--log-json", action="store_true", help="JSON-lines logs on stderr instead of bars")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("init", help="scaffold a workspace with a pipeline.toml")
    p.add_argument("dir")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--demo", action="store_true", help="generate the toy demo clips (the 'demo' DAG)")
    g.add_argument("--synthetic", action="store_true",
                   help="generate every synthetic raw dataset in its native format, with demo-sized "
                        "training parameters (the 'all' DAG: what `make demo` runs)")
    g.add_argument("--example", metavar="DAG", help="generate the example data of dags/DAG.py")
    p.add_argument("--clips", type=int, metavar="N", help="example clips per source (default: the example's own)")
    p.add_argument("--force", action="store_true", help="overwrite an existing pipeline.toml")
    p.set_defaults(func=cmd_init)

    def selection(p: argparse.ArgumentParser) -> None:
        p.add_argument("--dag", help="DAG name (default: run.dag in pipeline.toml)")
        p.add_argument("--stage", action="append", metavar="S", help="only S and what it needs (repeatable)")
        p.add_argument("--clips", metavar="GLOB", help="only clips whose id matches GLOB (per-clip stages only)")
        p.add_argument("--retry-quarantined", action="store_true", help="rerun quarantined clips even if unchanged")

    p = sub.add_parser("run", help="bring the DAG's outputs up to date")
    selection(p)
    p.add_argument("--executor", choices=["serial", "process", "dask"],
                   help="override executor.kind (dask: executor.address or a LocalCluster; docs/scale-out.md)")
    p.add_argument("--workers", type=int, metavar="N", help="override executor.workers")
    p.add_argument("--batch-size", type=int, metavar="N", help="clips per task (default automatic)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--keep-going", dest="keep_going", action="store_true", default=None,
                   help="quarantine failing clips and go on (default)")
    g.add_argument("--fail-fast", dest="keep_going", action="store_false", help="stop at the first failure")
    p.add_argument("--wait", action="store_true", help="wait for a concurrent run to finish instead of refusing")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("plan", help="list stale (stage, clip) pairs with the reason (nothing runs)")
    selection(p)
    p.add_argument("--json", action="store_true")
    p.add_argument("--limit", type=int, default=20, help="pairs shown per stage (text output)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("status", help="per-stage counts and the last run")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("explain", help="lineage of a clip or digest back to the source file bytes")
    p.add_argument("target", metavar="CLIP_OR_DIGEST")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_explain)

    p = sub.add_parser("verify", help="re-hash every blob and check every reference")
    p.add_argument("--repair", action="store_true", help="delete corrupt blobs so the next run rebuilds them")
    p.add_argument("--rebuild", action="store_true",
                   help="also recompute a sample of up-to-date units and compare their digests (nothing is written)")
    p.add_argument("--sample", type=int, default=3, metavar="N",
                   help="--rebuild: units per stage (a fixed, spread-out choice; 0 = all; default 3)")
    p.add_argument("--stage", action="append", metavar="NAME", help="--rebuild: only these stages")
    p.add_argument("--dag", help="--rebuild: the DAG (default: the workspace's)")
    p.set_defaults(func=cmd_verify, verify_extensions=[])

    p = sub.add_parser("gc", help="delete blobs that no current output references")
    p.add_argument("--dry-run", action="store_true")
    p.add_argument("--forget-stage", action="append", metavar="NAME",
                   help="first drop the outputs of this stage, which the DAG no longer defines (repeatable)")
    p.add_argument("--grace", type=float, default=3600.0, metavar="SECONDS",
                   help="when other workspaces share the blob store, keep blobs younger than this (default 3600)")
    p.set_defaults(func=cmd_gc)

    p = sub.add_parser("quarantine", help="clips that failed, with the reason")
    qs = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = qs.add_parser("list", help="every quarantine record")
    q.add_argument("--json", action="store_true")
    q = qs.add_parser("show", help="one record in full (traceback, input digests)")
    q.add_argument("clip")
    q.add_argument("--stage", help="needed when the clip is quarantined in several stages")
    q.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_quarantine)

    p = sub.add_parser("notices", help="every notice of a run (a run prints the first few of each stage)")
    p.add_argument("--run", type=int, metavar="ID", help="default: the last run that had any")
    p.add_argument("--stage", metavar="NAME", help="only this stage's notices")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_notices)
    add_plugin_commands(sub)
    return parser


PLUGIN_GROUP = "motionpipe.commands"


def add_plugin_commands(sub: Any) -> None:
    """Commands contributed by installed packages (entry points in ``motionpipe.commands``: a
    function taking the subparsers object). The engine's own commands stay domain-free; the
    project's dataset commands (convert, inspect, synth, ...) register themselves this way; an entry point
    may also extend ``verify`` (``add_verify_extension``)."""
    from importlib.metadata import entry_points

    for ep in sorted(entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
        ep.load()(sub)


@dataclass(frozen=True)
class VerifyExtension:
    """A check a plugin adds to ``motionpipe verify`` (docs/engine.md, "The CLI").

    ``add_arguments(parser)`` adds its options to the ``verify`` parser; ``run(args)`` prints its
    findings and returns an exit code (0 ok, 1 problems), or None when none of its options was given.
    """

    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]


def add_verify_extension(sub: Any, extension: VerifyExtension) -> None:
    """Extend ``verify`` of the subparsers object a ``motionpipe.commands`` entry point is given."""
    verify = sub.choices["verify"]
    extension.add_arguments(verify)
    verify.get_default("verify_extensions").append(extension)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except MotionpipeError as exc:
        print(f"motionpipe: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("motionpipe: interrupted; the next run resumes from what was recorded", file=sys.stderr)
        return 130
