"""The report in a real browser: headless Chromium over the DevTools protocol (stages/report/browser.py)
loads the page without console errors or exceptions, every image loads, and a screenshot is written.
Skips, saying why, only where no Chromium is installed (CI installs Debian's ``chromium`` in .ci/run)."""

from __future__ import annotations

import os
import shutil
import struct
from pathlib import Path

import pytest
from conftest import motionpipe

from stages.report.browser import check_page, find_chromium

pytest_plugins = ["report_workspace"]

# Looked for here, not through find_chromium (ours: a regression there must fail, not skip the file).
CHROMIUM = os.environ.get("MOTIONPIPE_CHROMIUM") or next(
    filter(None, map(shutil.which, ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"))), None)

pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="Chromium is not installed here (CI installs Debian's 'chromium' in .ci/run: apt-get install -y "
           "chromium; or set MOTIONPIPE_CHROMIUM to a Chromium executable)")


def test_find_chromium_finds_the_installed_browser():
    assert find_chromium() == CHROMIUM


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", "not a PNG file"
    return struct.unpack(">II", data[16:24])


def test_report_loads_cleanly_with_every_image_and_a_screenshot(report_built, tmp_path):
    ws, clip = report_built["ws"], report_built["clip"]
    out = motionpipe("-C", str(ws), "report", "-o", str(tmp_path / "r"), "--clip", clip, "--screenshot")
    index = Path(out.stdout.strip().splitlines()[-1])
    shot = index.parent / "screenshot.png"
    assert png_size(shot.read_bytes()) == (1280, 1000) and shot.stat().st_size > 20_000

    result = check_page(index, tmp_path / "again.png")
    assert result.problems == []
    assert result.title.startswith("motionpipe report")
    html = index.read_text()
    assert len(result.images) == html.count("<img ") > 20
    assert all(i["complete"] and i["width"] > 0 and i["height"] > 0 for i in result.images)
    srcs = {i["src"] for i in result.images}
    assert any(s.endswith(".gif") for s in srcs) and any(s.startswith("plots/") for s in srcs)

    from PIL import Image

    with Image.open(shot) as img:  # a rendered page, not a blank one
        lo, hi = img.convert("L").getextrema()
    assert hi - lo > 100


def test_the_check_catches_console_errors_exceptions_and_broken_images(tmp_path):
    page = tmp_path / "bad.html"
    page.write_text("<!DOCTYPE html><html><head><link rel='icon' href='data:,'><title>bad</title></head><body>"
                    "<img src='missing.png'><script>console.error('boom'); undefinedFunction();</script>"
                    "</body></html>")
    result = check_page(page, tmp_path / "bad.png")
    assert result.broken_images == ["missing.png"]
    assert any("boom" in m for m in result.console_errors)
    assert any("undefinedFunction" in m for m in result.exceptions)
    assert any("missing.png" in m for m in result.log_errors)  # the failed load is logged as an error
    assert png_size((tmp_path / "bad.png").read_bytes()) == (1280, 1000)
