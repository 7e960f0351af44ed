"""The complete demo (docs/demo.md): the ``all`` DAG is the union of every DAG, and a reduced demo
workspace (``init --synthetic --clips 6``, 2 training steps, 1 evaluation seed) run twice through
the CLI executes nothing the second time and keeps every stage digest; ``make demo`` then says so."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CLIPS = 6  # fewest clips at which every stage has what it needs (2 HumanAct12-Xpose clips for a covariance)


def motionpipe(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=timeout)


def run_end(proc: subprocess.CompletedProcess) -> dict:
    """The ``run_end`` event of a ``--log-json run`` (the run summary)."""
    events = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    ends = [e for e in events if e.get("event") == "run_end"]
    assert ends, f"no run_end event\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr[-3000:]}"
    return ends[-1]


# -- the union ---------------------------------------------------------------------------------
def test_all_dag_is_the_union_of_every_dag():
    from dags import all as everything

    members = everything.member_dags()
    names = {m.name for m in members}
    assert {"sources", "humanml3d", "ntu_xpose", "humanact12_xpose", "train_t2mgpt", "train_umcvae",
            "train_dsag"} <= names
    assert "demo" not in names and "all" not in names
    for member in members:
        missing = set(member.stage_map) - set(everything.dag.stage_map)
        assert not missing, f"{member.name}: {sorted(missing)} not in the all DAG"
        for name, st in member.stage_map.items():
            assert everything.dag.stage_map[name] is st
    assert set(everything.dag.sources) == {s for m in members for s in m.sources}
    assert all(src.optional for src in everything.dag.sources.values())
    # each trainer gets a demo-sized table, keyed only by fields its params declare
    params = everything.EXAMPLE_PARAMS
    for name in ("t2mgpt_vq", "t2mgpt_gpt", "umcvae_humanact12", "dsag_ntu"):
        assert params[name]["preset"] == "tiny" and params[name]["max_steps"] <= 200


def test_union_refuses_a_stage_name_defined_twice():
    from dags.all import union
    from pipeline import Dag, Input, Json, Source, stage
    from pipeline.errors import DagError

    def make(version: str):
        return stage(name="twin", version=version, inputs={"raw": Input("raw")}, output=Json)(lambda raw: {})

    a = Dag("a", sources=[Source("raw", pattern="*.txt")], stages=[make("1")])
    b = Dag("b", sources=[Source("raw", pattern="*.txt")], stages=[make("2")])
    with pytest.raises(DagError, match="stage 'twin' is defined differently in dags 'a' and 'b'"):
        union([a, b])
    c = Dag("c", sources=[Source("raw", pattern="*.json")], stages=[])
    with pytest.raises(DagError, match="source 'raw' differs between dags 'a' and 'c'"):
        union([a, c])
    assert list(union([a, a]).stage_map) == ["twin"]


# -- the reduced demo ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo_ws(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("demo") / "ws"
    proc = motionpipe("init", str(ws), "--synthetic", "--clips", str(CLIPS))
    assert proc.returncode == 0, proc.stderr
    toml = ws / "pipeline.toml"
    text = toml.read_text()
    assert '\ndag = "all"\n' in text and "[sources.expose]" in text and "[params.t2mgpt_vq]" in text
    text = re.sub(r"(?m)^max_steps = \d+$", "max_steps = 2", text)
    text = re.sub(r"(?m)^(seeds|repeats) = \d+$", r"\1 = 1", text)
    toml.write_text(text)
    return ws


@pytest.mark.slow
def test_second_demo_run_executes_no_action(demo_ws):
    from pipeline.stamp import main as stamp_main
    from pipeline.stamp import state_digest

    first = motionpipe("-C", str(demo_ws), "--log-json", "run", "--dag", "all")
    summary = run_end(first)
    assert first.returncode == 0 and summary["ok"] and summary["failed"] == 0, first.stderr[-3000:]
    assert summary["executed"] > 100
    digest = state_digest(demo_ws)
    stamp = demo_ws / ".demo-done"
    assert stamp_main([str(demo_ws), "--write", str(stamp)]) == 0

    second = motionpipe("-C", str(demo_ws), "--log-json", "run", "--dag", "all")
    again = run_end(second)
    assert second.returncode == 0 and again["ok"]
    assert again["executed"] == 0 and again["cached"] == 0 and again["failed"] == 0
    assert again["up to date"] == summary["executed"]
    assert state_digest(demo_ws) == digest  # every stage's heads and output digests unchanged
    assert stamp_main([str(demo_ws), "--check", str(stamp)]) == 0
    stamp.write_text("0" * 64 + "\n")
    assert stamp_main([str(demo_ws), "--check", str(stamp)]) == 1
    stamp.unlink()


@pytest.mark.slow
def test_make_demo_twice_the_second_is_a_no_op(demo_ws):
    """``make demo`` on the (already run) reduced workspace: exports + report once, then nothing."""
    if shutil.which("make") is None:
        pytest.skip("the make program is not installed")
    # The Makefile's VENV is the environment running these tests (.venv itself under `make test`);
    # `-o` keeps make from reinstalling it.
    venv = Path(sys.prefix)
    assert (venv / "bin" / "motionpipe").is_file() and (venv / "bin" / "python").is_file(), \
        f"{venv} has no bin/motionpipe and bin/python: install motionpipe (pip install -e .) in a venv"
    make = ["make", "--no-print-directory", f"VENV={venv}", "-o", f"{venv}/.installed", "demo", f"DEMO={demo_ws}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    first = subprocess.run(make, capture_output=True, text=True, cwd=REPO, env=env, timeout=600)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    index = demo_ws / "report" / "index.html"
    assert index.is_file() and f"demo report: {demo_ws}/report/index.html" in first.stdout
    written = {p: p.stat().st_mtime_ns for p in [index, *(demo_ws / "HumanML3D").rglob("*")] if p.is_file()}

    second = subprocess.run(make, capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert "demo is up to date: nothing to run" in second.stdout
    assert "(no-op: everything is up to date)" in second.stdout
    assert {p: p.stat().st_mtime_ns for p in written} == written  # nothing rewritten
