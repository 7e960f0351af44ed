"""Progress reporting: rich bars on a terminal, plain lines otherwise, JSON lines on request."""

from __future__ import annotations

import json
import sys
import time
from typing import Any, TextIO


class Reporter:
    """Interface (and the silent implementation)."""

    def stage_start(self, stage: str, total: int, skipped: int) -> None: ...
    def advance(self, stage: str, n: int) -> None: ...
    def stage_end(self, stage: str, summary: dict[str, Any]) -> None: ...
    def stage_idle(self, stage: str, note: str) -> None:
        """A stage that had nothing to do, with why (instead of stage_start/stage_end)."""
    def message(self, text: str) -> None: ...
    def close(self) -> None: ...


def counts_text(summary: dict[str, Any]) -> str:
    """``3 executed, 2 up to date``: the non-zero counts of a stage summary."""
    return ", ".join(f"{v} {k}" for k, v in summary.items() if v and k != "seconds")


class LineReporter(Reporter):
    """Plain lines on stderr: one at stage start/end and at most one every ``every`` seconds."""

    def __init__(self, stream: TextIO | None = None, every: float = 5.0):
        self.stream = stream or sys.stderr
        self.every = every
        self._state: dict[str, list[float]] = {}

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def stage_start(self, stage: str, total: int, skipped: int) -> None:
        now = time.monotonic()
        self._state[stage] = [total, 0, now, now]
        if total:
            self._print(f"[{stage}] {total} to do, {skipped} up to date")

    def advance(self, stage: str, n: int) -> None:
        st = self._state[stage]
        st[1] += n
        now = time.monotonic()
        if now - st[3] >= self.every and st[1] < st[0]:
            st[3] = now
            rate = st[1] / max(now - st[2], 1e-9)
            eta = (st[0] - st[1]) / rate if rate else float("inf")
            self._print(f"[{stage}] {int(st[1])}/{int(st[0])} clips, {rate:.1f} clips/s, ETA {eta:.0f}s")

    def stage_end(self, stage: str, summary: dict[str, Any]) -> None:
        self._print(f"[{stage}] done: {counts_text(summary) or 'nothing to do'} ({summary.get('seconds', 0):.2f}s)")

    def stage_idle(self, stage: str, note: str) -> None:
        self._print(f"[{stage}] {note}")

    def message(self, text: str) -> None:
        self._print(text)


class JsonReporter(Reporter):
    """One JSON object per line on stderr (``--log-json``): every start, end and message, and at
    most one ``progress`` event (``done`` of ``total`` so far) per stage every ``every`` seconds."""

    def __init__(self, stream: TextIO | None = None, every: float = 1.0):
        self.stream = stream or sys.stderr
        self.every = every
        self._state: dict[str, list[float]] = {}  # stage -> [total, done, last progress event]

    def _emit(self, **event: Any) -> None:
        event["time"] = time.time()
        print(json.dumps(event, sort_keys=True), file=self.stream, flush=True)

    def stage_start(self, stage: str, total: int, skipped: int) -> None:
        self._state[stage] = [total, 0, time.monotonic()]
        self._emit(event="stage_start", stage=stage, total=total, up_to_date=skipped)

    def advance(self, stage: str, n: int) -> None:
        st = self._state.setdefault(stage, [0, 0, time.monotonic()])
        st[1] += n
        now = time.monotonic()
        if now - st[2] >= self.every and st[1] < st[0]:
            st[2] = now
            self._emit(event="progress", stage=stage, done=int(st[1]), total=int(st[0]))

    def stage_end(self, stage: str, summary: dict[str, Any]) -> None:
        self._emit(event="stage_end", stage=stage, **summary)

    def stage_idle(self, stage: str, note: str) -> None:
        self._emit(event="stage_idle", stage=stage, note=note)

    def message(self, text: str) -> None:
        self._emit(event="message", text=text)


class RichReporter(Reporter):
    """A live rich progress bar per stage with clips/s and ETA."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.console = Console(stderr=True)
        self.progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            console=self.console, transient=False)
        self.progress.start()
        self._tasks: dict[str, Any] = {}
        self._start: dict[str, float] = {}

    def stage_start(self, stage: str, total: int, skipped: int) -> None:
        self._tasks[stage] = self.progress.add_task(stage, total=max(total, 1), rate="",
                                                    completed=0 if total else 1)
        self._start[stage] = time.monotonic()

    def advance(self, stage: str, n: int) -> None:
        task = self._tasks[stage]
        self.progress.advance(task, n)
        done = self.progress.tasks[task].completed
        rate = done / max(time.monotonic() - self._start[stage], 1e-9)
        self.progress.update(task, rate=f"{rate:.1f} clips/s")

    def stage_end(self, stage: str, summary: dict[str, Any]) -> None:
        task = self._tasks[stage]
        self.progress.update(task, completed=self.progress.tasks[task].total,
                             description=f"{stage}: {counts_text(summary) or 'up to date'}")

    def message(self, text: str) -> None:
        self.progress.console.print(text)

    def close(self) -> None:
        self.progress.stop()


def make_reporter(log_json: bool = False, quiet: bool = False) -> Reporter:
    if quiet:
        return Reporter()
    if log_json:
        return JsonReporter()
    if sys.stderr.isatty():
        return RichReporter()
    return LineReporter()
