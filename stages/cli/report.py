"""``motionpipe report -o DIR [--clip ID] [--dag NAME] [--screenshot]``: the workspace's static
HTML report (``DIR/index.html`` with ``plots/``, ``previews/``, ``eval/`` and ``report.json``).

The folder is built beside ``DIR`` under a temporary name and then swapped in, so a reader never
sees a half-written report; an existing ``DIR`` is replaced only when it holds a report (or nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path
from typing import Any

from pipeline.errors import MotionpipeError


def write_report(ws: Any, out: Path, dag: str | None = None, clip: str | None = None,
                 screenshot: bool = False) -> Path:
    """Build the report of ``ws`` into the folder ``out``; returns the path of ``index.html``."""
    from stages.report import html, plots
    from stages.report.collect import collect
    from stages.report.errors import ReportError

    out = Path(out).resolve()
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "index.html").exists())):
        raise ReportError(f"{out} exists and is not a report folder (no index.html); choose another -o")
    report = collect(ws, dag=dag, clip=clip)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    old = out.with_name(f".{out.name}.old")
    for leftover in (tmp, old):
        if leftover.exists():
            shutil.rmtree(leftover)
    tmp.mkdir()
    try:
        for rel, data in sorted(report.assets.items()):
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        figures = plots.make_all(report.data, tmp)
        (tmp / "report.json").write_text(json.dumps(report.data, indent=1, sort_keys=True) + "\n")
        (tmp / "index.html").write_text(html.render(report.data, figures), encoding="utf-8")
        if screenshot:
            from stages.report.browser import check_page

            result = check_page(tmp / "index.html", tmp / "screenshot.png")
            if result.problems:
                raise ReportError(f"{out}/index.html: " + "; ".join(result.problems))
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    finally:
        for leftover in (tmp, old):
            if leftover.exists():
                shutil.rmtree(leftover)
    return out / "index.html"


def cmd_report(args: argparse.Namespace) -> int:
    from pipeline.workspace import Workspace

    ws = Workspace.open(args.workspace)
    try:
        index = write_report(ws, Path(args.output), dag=args.dag, clip=args.clip, screenshot=args.screenshot)
    except OSError as exc:
        raise MotionpipeError(f"report {args.output}: {exc}") from None
    print(index)
    return 0


def report_arguments(p: argparse.ArgumentParser) -> None:
    """``motionpipe report`` (nothing heavy is imported here)."""
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="report folder (index.html and figures)")
    p.add_argument("--clip", metavar="ID", help="clip whose lineage is shown (default: the first clip id, sorted)")
    p.add_argument("--dag", metavar="NAME", help="DAG whose stage order the report follows (default: run.dag)")
    p.add_argument("--screenshot", action="store_true",
                   help="also open the page in headless Chromium: fail on console errors or broken images, "
                        "write screenshot.png")
