"""Benchmark: per-action overhead of the executors on trivial clip stages (clips/s, us/action).

Not a test: it prints figures. Every configuration builds a fresh workspace (own
``pipeline.toml`` and store; the generated stage code and raw clips are shared) from scratch,
``--repeat`` times (default 3; the median run is shown):

    serial                     reference: no processes, no pickling
    process, 1 worker          automatic batch size
    process, 2 workers         automatic batch size
    process, 2 workers         batch size 1 (cost of unbatched dispatch)

    .venv/bin/python bench/bench_executor_overhead.py                  # 2000 clips x 1 stage
    .venv/bin/python bench/bench_executor_overhead.py --clips 5000 --stages 2 --workers 1,2,4

Columns: ``end-to-end`` is the whole ``run_workspace`` call (scan, hashing the raw files,
planning, pool start-up, execution, commits); ``steady`` counts only what was committed after
the first batch came back, so it leaves out the spawn-pool start-up; ``in-item`` is the median
time a worker spent inside ``run_item`` (load inputs, call, validate, encode, write the blob),
read back from the manifest (``actions.seconds``), so ``steady - in-item`` is roughly
dispatch + IPC + commit. With 2 stages, "clips/s" figures count actions.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo root: `import pipeline`
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/: `import _toy`

import _toy  # noqa: E402


@dataclass
class Config:
    executor: str
    workers: int
    batch_size: int | None  # None: the config default (0 = automatic)

    @property
    def label(self) -> str:
        who = "serial" if self.executor == "serial" else f"process, {self.workers} worker{'s' * (self.workers > 1)}"
        return f"{who}, batch {'auto' if self.batch_size is None else self.batch_size}"

    @property
    def slug(self) -> str:
        return f"{self.executor}-w{self.workers}-b{self.batch_size or 'auto'}"


@dataclass
class Result:
    config: Config
    actions: int
    wall: float
    steady_actions: int
    steady_s: float
    startup: float  # first stage start -> first committed batch
    batch_seen: int  # largest batch committed (the automatic size, when automatic)
    item_us: float

    @property
    def rate(self) -> float:
        return self.actions / self.wall

    @property
    def steady_rate(self) -> float:
        return self.steady_actions / self.steady_s if self.steady_s > 0 else float("nan")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clips", type=int, default=2000, help="number of clips (default 2000)")
    p.add_argument("--stages", type=int, default=1, choices=[1, 2], help="chained trivial clip stages (default 1)")
    p.add_argument("--workers", default="1,2", help="process-executor worker counts, comma-separated (default 1,2)")
    p.add_argument("--repeat", type=int, default=3, help="runs per configuration, each in a fresh workspace; "
                   "the median (by steady rate) is reported (default 3)")
    p.add_argument("--no-serial", action="store_true", help="skip the serial reference run")
    p.add_argument("--no-batch1", action="store_true", help="skip the batch-size-1 run")
    p.add_argument("--dir", help="parent folder of the temporary workspaces "
                   "(default /dev/shm when it has room, else the system temp folder)")
    p.add_argument("--keep", action="store_true", help="keep the temporary workspaces (their path is printed)")
    return p.parse_args(argv)


def median_item_seconds(manifest_path: Path) -> float:
    """Median time inside ``run_item`` (the median leaves out one-off costs such as the first
    item of a worker importing numpy for the codec)."""
    db = sqlite3.connect(f"file:{manifest_path}?mode=ro", uri=True)
    try:
        seconds = [s for (s,) in db.execute("SELECT seconds FROM actions")]
    finally:
        db.close()
    return _toy.median(seconds) if seconds else 0.0


def run_one(root: Path, cfg: Config, args: argparse.Namespace, attempt: int) -> Result:
    from pipeline.runner import RunOptions, run_workspace
    from pipeline.workspace import Workspace

    ws_dir = root / f"ws-{cfg.slug}-{attempt}"
    ws_dir.mkdir()
    _toy.write_toml(ws_dir, code="../code", raw="../raw", executor=cfg.executor, workers=cfg.workers)
    ws = Workspace.open(ws_dir)
    reporter = _toy.TimingReporter()
    options = RunOptions(executor=cfg.executor, workers=cfg.workers, batch_size=cfg.batch_size,
                         command=f"bench {cfg.slug}")
    t0 = time.perf_counter()
    summary = run_workspace(ws, options, reporter)
    wall = time.perf_counter() - t0
    expected = args.clips * args.stages
    if not summary.ok or summary.executed != expected:
        raise SystemExit(f"{cfg.label}: run failed: ok={summary.ok} executed={summary.executed} "
                         f"(expected {expected}); failures: {summary.failures[:3]}")
    events = sorted(e for stage in reporter.advances.values() for e in stage)
    first_stage = min(reporter.starts, key=reporter.starts.get)
    t_first, n_first = events[0]
    return Result(config=cfg, actions=summary.executed, wall=wall,
                  steady_actions=summary.executed - n_first, steady_s=events[-1][0] - t_first,
                  startup=t_first - reporter.starts[first_stage], batch_seen=max(n for _, n in events),
                  item_us=median_item_seconds(ws.manifest_path) * 1e6)


def per_action_us(rate: float) -> float:
    return 1e6 / rate if rate > 0 else float("nan")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.repeat = max(1, args.repeat)
    worker_counts = [int(w) for w in args.workers.split(",") if w.strip()]
    configs: list[Config] = []
    if not args.no_serial:
        configs.append(Config("serial", 1, None))
    configs += [Config("process", w, None) for w in worker_counts]
    if not args.no_batch1 and worker_counts:
        configs.append(Config("process", max(worker_counts), 1))

    need = _toy.estimate_bytes(args.clips, args.stages) * len(configs) * max(1, args.repeat)
    base = _toy.pick_base_dir(args.dir, need)
    root = _toy.make_temp_dir(base, "motionpipe-bench-exec-")
    try:
        _toy.write_code(root / "code", args.stages)
        _toy.write_sources(root / "raw", args.clips)
        print(f"workspaces under {root}: {args.clips} clips x {args.stages} trivial clip stage"
              f"{'s' * (args.stages > 1)}, fresh store per run")
        results: list[Result] = []
        print(f"each configuration runs {args.repeat}x; shown: the run with the median steady rate "
              f"[steady range over the runs]")
        for cfg in configs:
            runs = sorted((run_one(root, cfg, args, i) for i in range(args.repeat)), key=lambda r: r.steady_rate)
            res = runs[len(runs) // 2]
            results.append(res)
            auto = f" (auto = {res.batch_seen})" if cfg.batch_size is None else ""
            spread = f" [{runs[0].steady_rate:.0f}-{runs[-1].steady_rate:.0f}]" if len(runs) > 1 else ""
            print(f"  {cfg.label + auto:<42} end-to-end {res.wall:6.2f} s {res.rate:7.0f} actions/s "
                  f"{per_action_us(res.rate):6.0f} us/action | steady {res.steady_rate:7.0f} actions/s{spread} "
                  f"{per_action_us(res.steady_rate):6.0f} us/action | start-up {res.startup:5.2f} s | "
                  f"in-item {res.item_us:4.0f} us", flush=True)

        unit = "clips/s" if args.stages == 1 else "actions/s"

        def fig(res: Result) -> str:
            return (f"{res.steady_rate:.0f} {unit} ({per_action_us(res.steady_rate):.0f} us/action) steady, "
                    f"{res.rate:.0f} {unit} end to end")

        process = [r for r in results if r.config.executor == "process" and r.config.batch_size is None]
        parts = []
        if process:
            head = max(process, key=lambda r: r.config.workers)
            parts.append(f"process executor: {head.config.workers} worker{'s' * (head.config.workers > 1)}, {args.clips} clips x {args.stages} "
                         f"stage{'s' * (args.stages > 1)}: {fig(head)} (pool start-up {head.startup:.2f} s)")
            parts += [f"{r.config.workers} worker{'s' * (r.config.workers > 1)}: {fig(r)}"
                      for r in process if r is not head]
        parts += [f"{r.config.workers} worker{'s' * (r.config.workers > 1)} batch size 1: {fig(r)}"
                  for r in results if r.config.executor == "process" and r.config.batch_size == 1]
        parts += [f"serial: {fig(r)}" for r in results if r.config.executor == "serial"]
        print("\n" + "; ".join(parts))
        return 0
    finally:
        if args.keep:
            print(f"kept: {root}")
        else:
            _toy.remove_tree(root)


if __name__ == "__main__":
    sys.exit(main())
