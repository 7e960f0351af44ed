"""``motionpipe report``: every section of the page carries the workspace's real numbers (counted
here independently, from the manifest, the stage outputs and exported files), a sources-only
workspace gets "no previews" / "no evaluation", rebuilds are byte-identical, and errors are clear."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from html.parser import HTMLParser
from pathlib import Path

import pytest
from conftest import motionpipe

pytest_plugins = ["report_workspace"]

SECTIONS = ["Overview", "Sources", "Quarantine", "Stages", "Shards", "Previews", "Evaluation", "Lineage"]


class _Tables(HTMLParser):
    """Tables of a page as lists of rows of cell texts; also every img src and h2/h3 heading."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self.headings: list[str] = []
        self._cell: list[str] | None = None
        self._heading: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "br" and self._cell is not None:
            self._cell.append("\n")
        elif tag == "img":
            self.images.append(dict(attrs)["src"])
        elif tag in ("h2", "h3"):
            self._heading = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag in ("h2", "h3") and self._heading is not None:
            self.headings.append("".join(self._heading).strip())
            self._heading = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._heading is not None:
            self._heading.append(data)


def parse(index: Path) -> _Tables:
    page = _Tables()
    page.feed(index.read_text(encoding="utf-8"))
    return page


def table(page: _Tables, first_header: str, column: str) -> list[dict[str, str]]:
    """The rows of the first table whose header row starts with ``first_header`` and has ``column``."""
    for t in page.tables:
        if t and t[0] and t[0][0] == first_header and column in t[0]:
            return [dict(zip(t[0], row)) for row in t[1:]]
    raise AssertionError(f"no table with headers {first_header!r}, {column!r}")


def num(text: str) -> float:
    return float(text.replace(",", ""))


@pytest.fixture
def built(report_built) -> dict[str, Path]:
    return report_built


def db(ws: Path) -> sqlite3.Connection:
    return sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite")


def read_outputs(ws: Path, stage: str):
    from pipeline.workspace import Workspace

    return Workspace.open(ws).read_outputs(stage)


def test_every_section_is_there_and_the_path_is_printed(built):
    index = built["index"]
    assert index.name == "index.html" and index.is_file()
    page = parse(index)
    for heading in SECTIONS:
        assert heading in page.headings
    text = index.read_text()
    assert "<script" not in text and "http://" not in text and "https://" not in text  # nothing external
    for src in page.images:
        assert not src.startswith(("/", "file:", "http")) and (index.parent / src).is_file(), src


def test_source_counts_frames_and_classes_match_the_outputs(built):
    ws, page = built["ws"], parse(built["index"])
    rows = {r["stage"]: r for r in table(page, "stage", "clips")}
    with db(ws) as con:
        counts = dict(con.execute("SELECT stage, COUNT(*) FROM outputs GROUP BY stage"))
    for stage in ("ntu_clip", "humanact12_clip", "uestc_clips", "amass_clips", "babel_segments", "h36m_d3_clip"):
        assert num(rows[stage]["clips"]) == counts[stage]
    ntu = read_outputs(ws, "ntu_clip")
    assert len(ntu) == 11  # 12 synthetic files, one truncated
    frames = [ntu[c]["joints"].shape[1] for c in ntu]
    assert num(rows["ntu_clip"]["frames"]) == sum(frames)
    assert num(rows["ntu_clip"]["min"]) == min(frames) and num(rows["ntu_clip"]["max"]) == max(frames)
    assert rows["ntu_clip"]["fps (clips)"] == "30 (11)"
    actors: dict[int, int] = {}
    for c in ntu:
        actors[ntu[c]["joints"].shape[0]] = actors.get(ntu[c]["joints"].shape[0], 0) + 1
    assert rows["ntu_clip"]["actors (clips)"] == ", ".join(f"{a} ({n})" for a, n in sorted(actors.items()))
    # clips per class of HumanAct12 (coarse labels), in the stage's class table
    h12 = read_outputs(ws, "humanact12_clip")
    per_class: dict[str, int] = {}
    for c in h12:
        name = h12[c]["meta"]["labels"][0]["name"]
        per_class[name] = per_class.get(name, 0) + 1
    tables = [t for t in page.tables if t and t[0][:3] == ["class id", "class", "clips"]]
    h12_table = next(t for t in tables if {r[1] for r in t[1:]} == set(per_class))
    assert {r[1]: int(r[2]) for r in h12_table[1:]} == per_class
    assert (built["index"].parent / "plots" / "lengths_humanact12_clip_0.svg").is_file()
    assert (built["index"].parent / "plots" / "classes_ntu_clip_0.png").exists() is False  # one figure each
    assert (built["index"].parent / "plots" / "classes_ntu_clip.png").is_file()


def test_quarantine_table_names_the_broken_file_and_its_reason(built):
    ws, broken = built["ws"], built["broken"]
    records = json.loads(motionpipe("-C", str(ws), "quarantine", "list", "--json").stdout)
    mine = [r for r in records if r["stage"] == "ntu_clip"]
    assert [r["clip"] for r in mine] == [broken.stem]
    rows = table(parse(built["index"]), "stage", "reason")
    row = next(r for r in rows if r["stage"] == "ntu_clip")
    assert row["clip"] == broken.stem and row["error"] == mine[0]["error_type"] == "NtuFormatError"
    assert row["reason"] == mine[0]["message"] and "truncated file" in row["reason"]
    assert f"source ntu: {broken.name}" in row["files"]


def test_stage_table_has_run_counts_and_cache_hits(built):
    ws = built["ws"]
    rows = {r["stage"]: r for r in table(parse(built["index"]), "stage", "cache hits")}
    with db(ws) as con:
        last = {s: (r, e, c, f) for s, r, e, c, f in con.execute(
            "SELECT stage, run_id, executed, cached, fresh FROM run_stages ORDER BY run_id")}
        ok = dict(con.execute("SELECT stage, COUNT(*) FROM heads WHERE status='ok' GROUP BY stage"))
    # humanact12_clip was last planned by the extras run, where all 12 clips were up to date
    run_id, executed, cached, fresh = last["humanact12_clip"]
    assert (executed, fresh) == (0, 12)
    h12 = rows["humanact12_clip"]
    assert num(h12["last run"]) == run_id and num(h12["cache hits"]) == cached + fresh == 12
    assert num(h12["executed (all runs)"]) == 12 and num(h12["ok"]) == ok["humanact12_clip"]
    assert num(rows["ntu_clip"]["quarantined"]) == 1 and num(rows["ntu_clip"]["failed"]) == 1
    assert rows["preview_fake"]["schema"] == "preview" and rows["eval_fake"]["granularity"] == "global"


def test_shard_sha256_equal_the_exported_files(built):
    ws, root = built["ws"], built["root"]
    motionpipe("-C", str(ws), "export", "shards", "--view", "actor", "--out", str(root / "actor_shards"))
    files = sorted((root / "actor_shards").rglob("*.tar"))
    assert files
    rows = table(parse(built["index"]), "split", "sha256")
    shown = {r["sha256"]: num(r["bytes"]) for r in rows}
    for f in files:
        assert shown[hashlib.sha256(f.read_bytes()).hexdigest()] == f.stat().st_size


def test_previews_and_evaluation_come_from_the_stage_outputs(built):
    ws, index = built["ws"], built["index"]
    page = parse(index)
    previews = read_outputs(ws, "preview_fake")
    gifs = sorted(p for p in page.images if p.startswith("previews/preview_fake/"))
    assert len(gifs) == len(previews) == 6
    first = previews[sorted(previews)[0]]
    assert (index.parent / gifs[0]).read_bytes() == first["gif"].tobytes()
    assert first["meta"]["label"] in index.read_text()
    classes = read_outputs(ws, "eval_fake")["*"]["metrics"]["length_analysis"]["classes"]
    rows = table(page, "class id", "generated mean")
    assert [(int(r["class id"]), num(r["real mean"]), num(r["generated mean"])) for r in rows] == \
        [(c["class_id"], round(c["real_mean"], 3), round(c["generated_mean"], 3)) for c in classes]
    metrics = {r["metric"]: r["value"] for r in table(page, "metric", "value")}
    assert metrics["fid"] == "1.25" and metrics["model"] == "fake"
    assert any(p.startswith("plots/eval_eval_fake_") for p in page.images)


def test_lineage_goes_from_the_source_file_to_the_shard(built):
    ws, clip = built["ws"], built["clip"]
    rows = table(parse(built["index"]), "step", "inputs")
    stages = [r["stage / source"] for r in rows]
    assert rows[0]["step"] == "source file"
    assert ("humanact12_actor", "humanact12poses.pkl") in [(r["stage / source"], r["unit -> output"]) for r in rows]
    assert stages.index("humanact12_actor_clips") < stages.index("actor_samples") \
        < stages.index("actor_shards") < stages.index("actor_shard_set")
    with db(ws) as con:
        unit = con.execute("SELECT unit FROM outputs WHERE stage='humanact12_actor_clips' AND clip=?",
                           (clip,)).fetchone()[0]
    assert next(r for r in rows if r["stage / source"] == "humanact12_actor_clips")["unit -> output"] \
        == f"[{unit}] -> {clip}"
    sample = next(r for r in rows if r["stage / source"] == "actor_samples")
    split = sample["unit -> output"].split("-> ")[1].split("/")[0]
    shard = next(r for r in rows if r["stage / source"] == "actor_shards")
    sha = hashlib.sha256(read_outputs(ws, "actor_shards")[shard["unit -> output"].split("-> ")[1]]["data"]
                         .tobytes()).hexdigest()
    assert shard["unit -> output"].startswith(f"[{split}/shard-") and sha in shard["digest"]


def test_a_workspace_without_clips_previews_or_shards_says_what_to_run(tmp_path):
    ws = tmp_path / "toy"
    motionpipe("init", str(ws), "--demo")
    motionpipe("-C", str(ws), "run", "--executor", "serial")
    index = Path(motionpipe("-C", str(ws), "report", "-o", str(tmp_path / "r")).stdout.strip())
    text = index.read_text()
    for empty in ("no canonical clip records", "no quarantined clips", "no shard sets", "no previews (run",
                  "no evaluation (run"):
        assert empty in text
    page = parse(index)
    for heading in SECTIONS:
        assert heading in page.headings
    data = json.loads((index.parent / "report.json").read_text())
    with db(ws) as con:
        first = con.execute("SELECT MIN(clip) FROM outputs WHERE clip != '*'").fetchone()[0]
    assert data["lineage"]["clip"] == first  # default: the first clip id in sorted order
    stages = {r["stage"]: r for r in table(page, "stage", "cache hits")}
    assert num(stages["load_clip"]["executed"]) == 24 and num(stages["load_clip"]["outputs"]) == 24


def test_rebuild_gives_identical_bytes_and_replaces_the_folder(built):
    ws, folder = built["ws"], built["index"].parent
    first = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    (folder / "stale.txt").write_text("x")
    motionpipe("-C", str(ws), "report", "-o", str(folder), "--clip", built["clip"])
    again = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert sorted(again) == sorted(first)  # stale.txt is gone with the old folder
    for rel, data in first.items():
        assert again[rel] == data, rel
    assert not list(folder.parent.glob(f".{folder.name}.*"))  # no temporary folder left


def test_errors_name_the_clip_and_refuse_a_foreign_folder(built, tmp_path):
    ws = built["ws"]
    out = motionpipe("-C", str(ws), "report", "-o", str(tmp_path / "r"), "--clip", "no_such_clip", check=False)
    assert out.returncode == 2 and "no_such_clip" in out.stderr and not (tmp_path / "r").exists()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    out = motionpipe("-C", str(ws), "report", "-o", str(foreign), check=False)
    assert out.returncode == 2 and "not a report folder" in out.stderr
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_page_text_is_escaped(built):
    from stages.report import html

    data = json.loads((built["index"].parent / "report.json").read_text())
    data["quarantine"] = [{"stage": "s", "unit": "<img src=x onerror=alert(1)>", "error_type": "E",
                           "message": "<script>alert(1)</script>", "run_id": 1, "files": ["a&b"], "more_files": 0}]
    data["sources"], data["evaluations"] = [], []
    page = html.render(data, {"classes": {}, "lengths": {}, "eval": {}, "times": None})
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<img src=x" not in page and "a&amp;b" in page


def test_fps_that_print_alike_are_merged():
    from stages.report.html import _fps

    # float32 rounding leaves 20.0 and 20.0000076 in one stage (HumanML3D): one "20" entry, summed
    assert _fps([[20.0, 56], [20.00000762939453, 10], [20.833333333333332, 2], [29.9999942779541, 1]]) == \
        "20 (66), 20.833 (2), 30 (1)"
    assert _fps([[30.0, 11]]) == "30 (11)"


def test_small_numbers_are_not_printed_as_zero():
    from stages.report.html import _num

    assert _num(0.009346001450843577) == "0.00935" and _num(0.0004278) == "0.000428"
    assert _num(0.0) == "0" and _num(1.25) == "1.25" and _num(0.30000000000000004) == "0.3"
    assert _num(1981) == "1,981" and _num(12345.67) == "12,345.7"


def test_time_plot_shows_what_the_current_outputs_cost_not_the_last_no_op_run(built):
    from stages.report.plots import timed_stages

    data = json.loads((built["index"].parent / "report.json").read_text())
    timed = dict(timed_stages(data["stages"]))
    h12 = next(s for s in data["stages"] if s["stage"] == "humanact12_clip")
    assert h12["executed"] == 0 and timed["humanact12_clip"] == h12["compute_seconds"] > 0
    assert timed["ntu_clip"] > 0 and "preview_fake" in timed
    assert timed_stages([{"stage": "x", "ok": 0, "quarantined": 0, "compute_seconds": 0.0}]) == []


def test_a_class_without_generated_clips_prints_a_dash(tmp_path):
    from stages.report import html, plots

    classes = [{"class_id": 1, "name": "walk", "real_mean": 40.0, "generated_mean": None, "real_count": 2,
                "generated_count": 0},
               {"class_id": 2, "name": "jump", "real_mean": None, "generated_mean": 12.5, "real_count": 0,
                "generated_count": 1}]
    entry = {"stage": "ev", "unit": "*", "metrics": [], "classes": classes, "stage_plot": None}
    assert plots.eval_lengths(entry, tmp_path, "e") == "e" and (tmp_path / "e.png").is_file()
    page = _Tables()
    page.feed(html._evaluation({"evaluations": [entry]}, {"eval": {0: "plots/e"}}))
    rows = [dict(zip(page.tables[0][0], r)) for r in page.tables[0][1:]]
    assert [(r["real mean"], r["generated mean"]) for r in rows] == [("40", "\u2013"), ("\u2013", "12.5")]


def test_a_preview_without_a_label_is_captioned_by_its_class_key():
    import numpy as np

    from stages.report.collect import previews

    class Ws:
        def read_outputs(self, stage):
            return {"class-none": {"gif": np.zeros(3, np.uint8), "sheet_png": np.zeros(2, np.uint8),
                                   "meta": {"clip": "c", "label": None, "class_id": None}}}

    assets: dict = {}
    [entry] = previews(Ws(), ["p"], {"p": "preview"}, assets)
    assert entry["items"][0]["label"] == "class-none" and sorted(assets) == ["previews/p/000.gif",
                                                                             "previews/p/000_sheet.png"]
