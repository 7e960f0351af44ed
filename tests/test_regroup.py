"""A grouped stage's groups are clip units downstream: per-group clip stages, incrementally."""

from __future__ import annotations

import json


def _setup(ws) -> None:
    for clip in ("c0", "c1", "c2", "c3", "c4", "c5"):
        (ws.root / "raw" / f"{clip}.txt").unlink()
    for clip, text in {"a_1": "1 2", "a_2": "3", "b_1": "4", "b_2": "5 6", "c_1": "7"}.items():
        ws.write_clip(clip, text)
    ws.edit("pipeline.toml", 'dag = "toydags:dag"', 'dag = "toydags:regroup_dag"')


def _stage(ws, name: str) -> dict:
    return next(s for s in json.loads(ws.cli("status", "--json").stdout)["stages"] if s["stage"] == name)


def test_clip_stage_runs_once_per_group_and_only_changed_groups_rerun(toy):
    _setup(toy)
    out = toy.cli("run")
    assert "17 executed" in out.stdout  # 5 parse + 3 gather + 3 per_group + 5 stamped + 1 sized
    assert _stage(toy, "per_group")["outputs"] == 3
    assert "no-op" in toy.cli("run").stdout
    toy.write_clip("b_2", "5 7")
    assert "5 executed" in toy.cli("run").stdout  # parse b_2, gather b, per_group b, stamped b_2, sized
    (toy.root / "raw" / "c_1.txt").unlink()
    toy.cli("run")
    assert _stage(toy, "per_group")["outputs"] == 2


def test_group_values_reach_the_clip_stage(toy):
    _setup(toy)
    toy.cli("run")
    out = toy.cli("explain", "a").stdout
    assert "gather" in out and "per_group" in out and "a_1" in out and "a_2" in out


def test_verify_rebuild_recomputes_a_sample_and_catches_different_bytes(toy):
    _setup(toy)
    toy.cli("run", env={"TOY_STAMP": "1"})
    out = toy.cli("verify", "--rebuild", "--sample", "2", env={"TOY_STAMP": "1"}).stdout
    assert "rebuilt 9 units: identical bytes" in out  # 2 of each clip/group stage, 1 sized
    bad = toy.cli("verify", "--rebuild", "--sample", "0", "--stage", "stamped", env={"TOY_STAMP": "2"}, check=False)
    assert bad.returncode == 1
    assert bad.stdout.count("stamped") == 5 and "different bytes" in bad.stdout
    assert "rebuilt 5 units: 5 differ, 0 failed" in bad.stdout


def test_group_by_may_ask_for_the_stored_size_of_each_input(toy):
    from pipeline.workspace import Workspace

    _setup(toy)
    toy.cli("run")
    ws = Workspace.open(toy.root)
    parsed = ws.read_outputs("parse").digests
    total = sum(ws.blobs.path(d).stat().st_size for d in parsed.values())
    assert set(ws.read_outputs("sized")) == {f"all-{total}"}
