"""A small workspace for the report tests: the synthetic ``sources`` DAG with one broken NTU file,
then a tiny extra DAG with fake preview and evaluation stages (their outputs match the
``preview`` and ``eval_metrics`` schemas) over the HumanAct12 clips, and its report.

A pytest plugin (``pytest_plugins = ["report_workspace"]``): the session fixture ``report_built``
is built once for tests/test_report.py and tests/test_report_browser.py together."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from conftest import motionpipe

EXTRAS = '''"""Fake preview / evaluation stages for the report tests (same schemas as the real ones)."""

import io

import numpy as np

from pipeline import Array, Dag, Input, Json, Schema, Source, stage
from stages.datasets import humanact12 as s

PREVIEW = Schema(name="preview", version="1", fields={"gif": Array("uint8", (None,)),
                 "sheet_png": Array("uint8", (None,)), "meta": Json()})
EVAL_METRICS = Schema(name="eval_metrics", version="1",
                      fields={"metrics": Json(), "length_plot_png": Array("uint8", (None,))})


def by_action(ids, params):
    """One group per HumanAct12 action code (``...A0201`` -> ``A02``)."""
    groups = {}
    for clip in ids:
        groups.setdefault(clip[-5:-2], []).append(clip)
    return groups


def _image(colour, fmt, frames=1):
    from PIL import Image

    images = [Image.new("RGB", (48, 32), tuple((c + 40 * i) % 256 for c in colour)) for i in range(frames)]
    buf = io.BytesIO()
    if fmt == "GIF":
        images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=100, loop=0)
    else:
        images[0].save(buf, format="PNG")
    return np.frombuffer(buf.getvalue(), np.uint8).copy()


@stage(name="preview_fake", version="1", inputs={"clips": Input("humanact12_clip")}, output=PREVIEW,
       granularity="group", group_by=by_action)
def preview_fake(clips, group_id):
    clip = sorted(clips)[0]
    meta = clips[clip]["meta"]
    label = meta["labels"][0]
    colour = (30 * len(clips) % 256, 90, 160)
    return {"gif": _image(colour, "GIF", 3), "sheet_png": _image(colour, "PNG"),
            "meta": {"clip": clip, "label": label["name"], "class_id": label["id"], "source": meta["source"],
                     "frames": int(clips[clip]["joints"].shape[1]), "fps": meta["fps"]}}


@stage(name="eval_fake", version="1", inputs={"clips": Input("humanact12_clip")}, output=EVAL_METRICS,
       granularity="global")
def eval_fake(clips):
    lengths = {}
    for clip in clips:
        rec = clips[clip]
        label = rec["meta"]["labels"][0]
        lengths.setdefault((label["id"], label["name"]), []).append(int(rec["joints"].shape[1]))
    classes = [{"class_id": cid, "name": name, "real_mean": float(np.mean(v)), "generated_mean": float(np.mean(v)) * 0.5,
                "real_count": len(v), "generated_count": 2 * len(v)} for (cid, name), v in sorted(lengths.items())]
    return {"metrics": {"model": "fake", "fid": 1.25, "length_analysis": {"classes": classes}},
            "length_plot_png": _image((200, 100, 50), "PNG")}


dag = Dag("report_extras", sources=[Source("humanact12", pattern="*.npy")],
          stages=[s.humanact12_clip, preview_fake, eval_fake])
'''


def broken_ntu_file(ws: Path) -> Path:
    """The NTU file the builder truncates (the first in sorted order)."""
    return sorted((ws / "raw" / "ntu").glob("*.skeleton"))[0]


def build(ws: Path) -> None:
    """Init ``ws`` (``--example sources``), break one NTU file, run ``sources`` (exit 1: one clip is
    quarantined), then run the extras DAG."""
    motionpipe("init", str(ws), "--example", "sources")
    broken = broken_ntu_file(ws)
    lines = broken.read_text().splitlines(keepends=True)
    broken.write_text("".join(lines[: len(lines) // 3]))
    run = motionpipe("-C", str(ws), "run", "--executor", "serial", check=False)
    assert run.returncode == 1, run.stdout + run.stderr
    (ws / "extras").mkdir()
    (ws / "extras" / "report_extras.py").write_text(EXTRAS)
    with open(ws / "pipeline.toml", "a") as f:
        f.write('\n[engine]\npython_path = ["extras"]\n')
    motionpipe("-C", str(ws), "run", "--executor", "serial", "--dag", "report_extras:dag")


@pytest.fixture(scope="session")
def report_built(tmp_path_factory) -> dict:
    """The workspace and its report (lineage of the first ``humanact12_actor_clips`` clip, which the
    actor view shards)."""
    root = tmp_path_factory.mktemp("report")
    ws = root / "ws"
    build(ws)
    with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as con:
        clip = con.execute("SELECT MIN(clip) FROM outputs WHERE stage='humanact12_actor_clips'").fetchone()[0]
    out = motionpipe("-C", str(ws), "report", "-o", str(root / "report"), "--clip", clip)
    index = Path(out.stdout.strip().splitlines()[-1])
    return {"ws": ws, "index": index, "root": root, "clip": clip, "broken": broken_ntu_file(ws)}
