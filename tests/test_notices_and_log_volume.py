"""Logs stay readable at release size: notices beyond the first few per stage are counted (and all
kept in the manifest), and plain / JSON progress lines are rate-limited per stage."""

from __future__ import annotations

import io
import json

import pytest

from pipeline import progress
from pipeline.runner import NOTICE_LINES


def _union_workspace(make_toy, clips: int):
    ws = make_toy(n_clips=clips)
    (ws.root / "more").mkdir()
    for i in range(clips):  # every clip on both sides: one notice each
        (ws.root / "more" / f"c{i}.txt").write_text("1 1\n")
    ws.set_params('[sources.more]\npath = "more"')
    ws.edit("pipeline.toml", 'dag = "toydags:dag"', 'dag = "toydags:union_dag"')
    return ws


def test_notices_past_the_first_few_are_counted_and_all_are_kept(make_toy):
    ws = _union_workspace(make_toy, 30)
    out = ws.cli("run")
    log = out.stdout + out.stderr
    shown = [line for line in log.splitlines() if line.startswith("notice: either c")]
    assert len(shown) == NOTICE_LINES
    assert f"notice: either: {30 - NOTICE_LINES} more notices not shown (motionpipe notices --stage either)" in log
    listed = json.loads(ws.cli("notices", "--stage", "either", "--json").stdout)
    assert sorted(n["unit"] for n in listed["notices"]) == sorted(f"c{i}" for i in range(30))
    assert all(n["text"].endswith("is on both sides; its values are zeroed") for n in listed["notices"])
    text = ws.cli("notices").stdout
    assert text.startswith(f"run {listed['run_id']}: 30 notices") and "either c29: clip c29" in text
    ws.cli("run")  # a no-op run records none: the listing still shows the run that had them
    assert json.loads(ws.cli("notices", "--json").stdout)["run_id"] == listed["run_id"]
    assert ws.cli("notices", "--run", "999").stdout.strip() == "no notices in run 999"


def test_a_few_notices_are_all_printed_without_a_summary_line(make_toy):
    ws = _union_workspace(make_toy, 3)
    out = ws.cli("run")
    log = out.stdout + out.stderr
    assert sum(line.startswith("notice: either c") for line in log.splitlines()) == 3
    assert "more notices not shown" not in log


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("kind", ["line", "json"])
def test_progress_lines_are_rate_limited_per_stage(monkeypatch, kind):
    clock = _Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    stream = io.StringIO()
    reporter = progress.LineReporter(stream) if kind == "line" else progress.JsonReporter(stream)
    units, step = 100_000, 0.001  # 100,000 units in 100 s of (fake) time
    reporter.stage_start("big", units, 0)
    for _ in range(units):
        clock.now += step
        reporter.advance("big", 1)
    reporter.stage_end("big", {"executed": units, "seconds": 100.0})
    lines = stream.getvalue().splitlines()
    every = 5.0 if kind == "line" else 1.0
    assert len(lines) <= 2 + 100 / every + 1  # start, end, one per interval
    assert len(lines) >= 2 + 100 / every - 2  # ... and progress is still reported
    if kind == "json":
        events = [json.loads(line) for line in lines]
        done = [e["done"] for e in events if e["event"] == "progress"]
        assert done == sorted(done) and all(e["total"] == units for e in events if e["event"] == "progress")
    else:
        assert "clips/s" in lines[1] and lines[-1].startswith("[big] done: 100000 executed")
