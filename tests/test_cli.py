"""The command line: config errors, help speed, plan/status/explain/gc output."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from conftest import REPO


def motionpipe(*args: str, cwd=REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, cwd=cwd)


def test_help_is_fast_and_imports_nothing_heavy():
    start = time.perf_counter()
    out = motionpipe("--help")
    elapsed = time.perf_counter() - start
    assert out.returncode == 0 and "plan" in out.stdout and "quarantine" in out.stdout
    assert elapsed < 1.0, f"motionpipe --help took {elapsed:.2f}s"
    probe = subprocess.run([sys.executable, "-c", "import sys, pipeline.cli; "
                            "print(sorted(m for m in ('numpy','torch','jax','cv2','rich') if m in sys.modules))"],
                           capture_output=True, text=True, cwd=REPO)
    assert probe.stdout.strip() == "[]"


@pytest.mark.parametrize("snippet, expected", [
    ("[stor]\npath='x'", "pipeline.toml: unknown key 'stor'"),
    ("[executor]\nworkers = 'two'", "pipeline.toml: executor.workers must be an integer, got str 'two'"),
    ("[executor]\nkind = 'threads'", "pipeline.toml: executor.kind must be one of serial, process"),
    ("[executor]\nthreads = 2", "pipeline.toml: unknown key 'executor.threads'"),
    ("[sources.extra]\npath = 'nowhere'", "pipeline.toml: sources.extra.path: "),
    ("[params.scale]\nfactr = 2.0", "pipeline.toml: params.scale.factr: unknown parameter"),
    ("[params.scale]\nfactor = 'big'", "pipeline.toml: params.scale.factor must be a number"),
    ("[params.nosuch]\nx = 1", "pipeline.toml: params.nosuch: no DAG has a stage 'nosuch'"),
    ("[run\n", "pipeline.toml: not valid TOML"),
])
def test_malformed_config_gives_one_line_naming_the_key(toy, snippet, expected):
    toy.append("pipeline.toml", "\n" + snippet + "\n")
    if snippet.startswith("[executor]"):  # a second [executor] table would be a TOML error
        text = (toy.root / "pipeline.toml").read_text().replace('[executor]\nkind = "serial"\nworkers = 2\n', "", 1)
        (toy.root / "pipeline.toml").write_text(text)
    for command in (["run"], ["plan"]):
        out = toy.cli(*command, check=False)
        assert out.returncode == 2
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1, out.stderr
        assert expected in lines[0]
        assert "Traceback" not in out.stderr


def test_params_of_another_dags_stages_are_allowed(toy):
    toy.set_params("[params.scale]\nfactor = 3.0")
    toy.run("--dag", "toydags:probe_dag")  # probe_dag has no 'scale' stage: the table is for 'toy'


def test_missing_source_folder_is_named(toy):
    import shutil

    shutil.rmtree(toy.root / "meta")
    out = toy.cli("run", check=False)
    assert out.returncode == 2
    assert "sources.meta.path" in out.stderr and str(toy.root / "meta") in out.stderr


def test_relative_paths_resolve_against_the_toml_folder(toy, tmp_path):
    out = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(toy.root / "pipeline.toml"), "run"],
                         capture_output=True, text=True, cwd=tmp_path,
                         env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0, out.stderr
    assert (toy.root / ".motionpipe" / "manifest.sqlite").exists()


def test_plan_json_lists_stage_clip_reason(toy):
    rows = toy.plan()
    assert {"stage", "clip", "reason", "state"} <= set(rows[0])
    assert {(r["stage"], r["reason"]) for r in rows if r["stage"] == "parse"} == {("parse", "new clip")}
    toy.run()
    assert toy.plan() == []
    text = toy.cli("plan").stdout
    assert "everything is up to date" in text


def test_status_json(toy):
    toy.run()
    info = json.loads(toy.cli("status", "--json").stdout)
    by_stage = {s["stage"]: s for s in info["stages"]}
    assert by_stage["parse"]["ok"] == 6 and by_stage["square"]["outputs"] == 12
    assert info["last_run"]["status"] == "ok"


def test_explain_reaches_the_source_file_bytes(toy):
    toy.run()
    tree = json.loads(toy.cli("explain", "c2/part1", "--json").stdout)
    root = tree["roots"][0]
    assert root["stage"] == "offset"  # the most downstream output of that clip

    def walk(node):
        yield node
        for child in node.get("inputs", []):
            yield from walk(child["node"])

    sources = [n for n in walk(root) if n["kind"] == "source"]
    assert any(n["rel"] == "c2.txt" for n in sources)
    import hashlib

    digest = hashlib.sha256((toy.root / "raw" / "c2.txt").read_bytes()).hexdigest()
    assert any(n["digest"] == digest for n in sources)
    by_digest = toy.cli("explain", root["digest"][:12]).stdout
    assert "source raw: c2.txt" in by_digest


def test_explain_unknown_target(toy):
    toy.run()
    out = toy.cli("explain", "nope", check=False)
    assert out.returncode == 2 and "no clip or digest 'nope'" in out.stderr


def test_gc_drops_only_unreferenced_blobs(toy):
    toy.run()
    toy.set_params("[params.scale]\nfactor = 5.0")
    toy.run()
    dry = toy.cli("gc", "--dry-run").stdout
    assert "would remove" in dry and not dry.startswith("would remove 0 ")
    toy.cli("gc")
    assert toy.cli("verify").returncode == 0
    assert "removed 0 " in toy.cli("gc").stdout
    assert toy.plan() == []


def test_log_json_lines(toy):
    out = toy.cli("--log-json", "run")
    events = [json.loads(line) for line in out.stderr.splitlines()]
    kinds = {e["event"] for e in events}
    assert {"stage_start", "stage_end", "run_end"} <= kinds
    assert events[-1]["executed"] == 59


def test_init_scaffolds_a_valid_workspace(tmp_path):
    out = motionpipe("init", str(tmp_path / "w"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "w" / "pipeline.toml").exists()
    again = motionpipe("init", str(tmp_path / "w"))
    assert again.returncode == 2 and "already exists" in again.stderr
    bad = motionpipe("-C", str(tmp_path / "w"), "run")
    assert bad.returncode == 2 and "run.dag is not set" in bad.stderr


def test_demo_workspace_runs_then_is_a_noop(tmp_path):
    ws = str(tmp_path / "demo")
    assert motionpipe("init", ws, "--demo").returncode == 0
    first = motionpipe("-C", ws, "run", "--workers", "2")
    assert first.returncode == 0, first.stderr
    second = motionpipe("-C", ws, "run")
    assert "no-op" in second.stdout


def test_plan_before_the_first_run_writes_nothing(toy):
    rows = toy.plan()
    assert rows and not (toy.root / ".motionpipe").exists()


def test_progress_bars_on_a_terminal(toy):
    """On a TTY, run draws rich bars with clips/s; piped, it prints plain lines."""
    import os
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "-C", str(toy.root), "run"], stdout=slave,
                            stderr=slave, cwd=REPO, env={**os.environ, "COLUMNS": "120", "TERM": "xterm"})
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=60)
    os.close(master)
    screen = b"".join(chunks).decode("utf-8", "replace")
    assert proc.returncode == 0
    assert "clips/s" in screen and "━" in screen  # rich's bar glyph
    piped = toy.cli("run")
    assert "━" not in piped.stderr


def test_manifest_of_another_schema_version_is_refused(toy):
    toy.run()
    with toy.db() as db:
        db.execute("UPDATE meta SET value='0' WHERE key='schema_version'")
    for command in (("run",), ("plan",), ("status",)):
        out = toy.cli(*command, check=False)
        assert out.returncode == 2 and "manifest schema version 0" in out.stderr and "Traceback" not in out.stderr


def test_gc_names_stages_the_dag_dropped_and_frees_them_only_when_asked(toy):
    toy.cli("run")
    toy.edit("pipeline.toml", 'dag = "toydags:dag"', 'dag = "toydags:probe_dag"')  # parse, scale, ... are gone
    out = toy.cli("gc").stdout
    assert out.startswith("removed 0 unreferenced blobs")
    assert "the DAG no longer defines: " in out and "parse (6)" in out and "--forget-stage NAME" in out
    refused = toy.cli("gc", "--forget-stage", "threads", check=False)  # a stage of the current DAG
    assert refused.returncode == 2 and "threads" in refused.stderr
    dry = toy.cli("gc", "--dry-run", "--forget-stage", "parse").stdout
    assert dry.startswith("would remove ") and "parse (6)" not in dry
    assert "parse (6)" in toy.cli("gc").stdout  # the dry run dropped nothing
    freed = toy.cli("gc", "--forget-stage", "parse").stdout
    assert int(freed.split()[1]) > 0 and "parse (" not in freed
    status = json.loads(toy.cli("status", "--json").stdout)
    assert "parse" not in {s["stage"] for s in status["stages"]}
