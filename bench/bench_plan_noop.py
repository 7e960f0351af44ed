"""Benchmark: a no-op ``plan`` over a fully built workspace (default 100,000 clips x 5 stages).

Target: <= 2 s for 100k clips x 5 chained per-clip stages. Not a test: it prints figures.

    .venv/bin/python bench/bench_plan_noop.py                 # 100k clips, temp dir in /dev/shm
    .venv/bin/python bench/bench_plan_noop.py --clips 2000 --profile
    .venv/bin/python bench/bench_plan_noop.py --keep          # keep the built workspace ...
    .venv/bin/python bench/bench_plan_noop.py --reuse DIR     # ... and time plans on it again

Steps: write a workspace (``code/`` package with 5 chained trivial stages, a DAG module,
``raw/`` with one small distinct text file per clip), build it once in-process (serial
executor, large batches), then time ``pipeline.workspace.plan_all`` in-process several times
and ``python -m pipeline -C DIR plan --json`` once as a subprocess, checking that every
planned (stage, clip) pair is ``fresh``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo root: `import pipeline`
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/: `import _toy`

import _toy  # noqa: E402

N_STAGES = 5


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clips", type=int, default=100_000, help="number of clips (default 100000)")
    p.add_argument("--stages", type=int, default=N_STAGES, choices=[N_STAGES],
                   help="chained per-clip stages (fixed at 5)")
    p.add_argument("--dir", help="parent folder of the temporary workspace "
                   "(default /dev/shm when it has room, else the system temp folder)")
    p.add_argument("--keep", action="store_true", help="keep the temporary workspace (its path is printed)")
    p.add_argument("--reuse", metavar="WS", help="time plans on a workspace kept by an earlier --keep "
                   "(no write, no build; --clips is ignored)")
    p.add_argument("--repeat", type=int, default=3, help="in-process plans to time (default 3)")
    p.add_argument("--no-cli", action="store_true", help="skip the CLI subprocess timing")
    p.add_argument("--profile", action="store_true", help="cProfile one extra in-process plan, print the top 25")
    p.add_argument("--build-executor", choices=["serial", "process"], default="serial",
                   help="executor of the populating build (default serial)")
    p.add_argument("--build-workers", type=int, default=2, help="workers of a process build (default 2)")
    p.add_argument("--build-batch-size", type=int, default=1000, help="batch size of the build (default 1000)")
    p.add_argument("-q", "--quiet", action="store_true", help="no build progress lines on stderr")
    return p.parse_args(argv)


def build(ws_dir: Path, args: argparse.Namespace) -> float:
    from pipeline.progress import LineReporter, Reporter
    from pipeline.runner import RunOptions, run_workspace
    from pipeline.workspace import Workspace

    ws = Workspace.open(ws_dir)
    reporter = Reporter() if args.quiet else LineReporter(every=15.0)
    options = RunOptions(executor=args.build_executor, workers=args.build_workers,
                         batch_size=args.build_batch_size, command="bench build")
    t0 = time.perf_counter()
    summary = run_workspace(ws, options, reporter)
    seconds = time.perf_counter() - t0
    expected = args.clips * args.stages
    if not summary.ok or summary.executed != expected:
        raise SystemExit(f"build failed: ok={summary.ok} executed={summary.executed} (expected {expected}); "
                         f"failures: {summary.failures[:3]}")
    return seconds


def check_fresh(plans: list) -> tuple[int, dict[str, int], int]:
    """(pairs planned, counts by state, units removed).

    Up-to-date units are either ``UnitPlan``s with state "fresh" in ``StagePlan.units`` or, in
    engines with the no-op fast path, plain ids in ``StagePlan.fresh_units``; both are counted.
    """
    counts: dict[str, int] = {}
    pairs = removed = 0
    for p in plans:
        fast = len(getattr(p, "fresh_units", ()))
        pairs += len(p.units) + fast
        removed += len(p.removed)
        if fast:
            counts["fresh"] = counts.get("fresh", 0) + fast
        for u in p.units:
            counts[u.state] = counts.get(u.state, 0) + 1
        if p.skipped:
            counts["skipped stage"] = counts.get("skipped stage", 0) + 1
    return pairs, counts, removed


def time_cli(ws_dir: Path) -> tuple[float, float, list]:
    """Wall time of ``python -m pipeline -C WS plan --json`` (and of ``--help``, the start-up floor)."""
    cmd = [sys.executable, "-m", "pipeline", "-C", str(ws_dir), "plan", "--json"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=_toy.REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cli_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr}")
    rows = json.loads(proc.stdout)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", "--help"], cwd=_toy.REPO, stdout=subprocess.DEVNULL,
                   check=True)
    help_s = time.perf_counter() - t0
    return cli_s, help_s, rows


def profile_plan(ws, dag) -> None:
    from pipeline.workspace import plan_all

    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    plan_all(ws, dag)
    prof.disable()
    seconds = time.perf_counter() - t0
    for order, top, title in (("cumulative", 25, "cumulative time"), ("tottime", 15, "own (self) time")):
        buf = io.StringIO()
        stats = pstats.Stats(prof, stream=buf)
        stats.sort_stats(order).print_stats(top)
        text = buf.getvalue()
        body = text[text.find("   ncalls"):] if "   ncalls" in text else text
        print(f"\n--- cProfile of one no-op plan ({seconds:.2f} s under the profiler), top {top} by {title} ---")
        print(body.rstrip())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.repeat = max(1, args.repeat)
    from pipeline.workspace import Workspace, plan_all

    root: Path | None = None
    build_s: float | None = None
    try:
        if args.reuse:
            ws_dir = Path(args.reuse).resolve()
            print(f"workspace: {ws_dir} (reused, not rebuilt)")
        else:
            need = _toy.estimate_bytes(args.clips, args.stages)
            base = _toy.pick_base_dir(args.dir, need)
            root = _toy.make_temp_dir(base, "motionpipe-bench-plan-")
            ws_dir = root / "ws"
            print(f"workspace: {ws_dir} ({args.clips} clips x {args.stages} stages, needs ~{need / 2**30:.1f} GiB)")
            t0 = time.perf_counter()
            _toy.make_workspace(ws_dir, args.clips, args.stages)
            print(f"wrote {args.clips} source files in {_toy.fmt_s(time.perf_counter() - t0)}")
            print(f"building ({args.build_executor} executor, batch size {args.build_batch_size}) ...", flush=True)
            build_s = build(ws_dir, args)
            actions = args.clips * args.stages
            print(f"build: {actions} actions in {build_s:.1f} s ({actions / build_s:.0f} actions/s, "
                  f"{build_s / actions * 1e6:.0f} us/action)")

        ws = Workspace.open(ws_dir)
        dag = ws.load_dag()
        t0 = time.perf_counter()
        plan_all(ws, dag)  # warm-up: code-digest parse cache, OS caches; reported, not counted
        print(f"first (warm-up) plan_all: {time.perf_counter() - t0:.3f} s")

        times: list[float] = []
        plans: list = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            plans = plan_all(ws, dag)
            times.append(time.perf_counter() - t0)
        pairs, counts, removed = check_fresh(plans)
        clips = len(plans[0].units) + len(getattr(plans[0], "fresh_units", ())) if plans else 0
        n_stages = len(plans)
        print(f"in-process plan_all x{args.repeat}: " + ", ".join(f"{t:.3f}" for t in times) +
              f" s -> best {min(times):.3f} s, median {_toy.median(times):.3f} s")
        print(f"planned {pairs} (stage, clip) pairs: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) +
              (f", {removed} removed" if removed else ""))
        all_fresh = counts.get("fresh", 0) == pairs and not removed and len(counts) == 1
        print("all planned units fresh: " + ("yes" if all_fresh else "NO"))

        cli_text = ""
        if not args.no_cli:
            cli_s, help_s, rows = time_cli(ws_dir)
            print(f"CLI '{Path(sys.executable).name} -m pipeline -C WS plan --json': {cli_s:.3f} s "
                  f"(interpreter + CLI start-up alone, 'pipeline --help': {help_s:.3f} s); "
                  f"{len(rows)} non-fresh rows printed")
            all_fresh = all_fresh and not rows
            cli_text = f"; CLI {cli_s:.2f} s"

        if args.profile:
            profile_plan(ws, dag)

        extra = f"; build {build_s:.0f} s" if build_s is not None else ""
        print(f"\nno-op plan: {clips} clips x {n_stages} stages = {pairs} pairs in {min(times):.2f} s "
              f"(best of {args.repeat}, in-process; median {_toy.median(times):.2f} s){cli_text}{extra}")
        return 0 if all_fresh else 1
    finally:
        if root is not None:
            if args.keep:
                print(f"kept: {root} (time again with --reuse {root / 'ws'})")
            else:
                _toy.remove_tree(root)


if __name__ == "__main__":
    sys.exit(main())
