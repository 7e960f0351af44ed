"""A clip stage whose ports are all optional runs once per clip of the union of its ports."""

from __future__ import annotations

import json


def _setup(ws) -> None:
    (ws.root / "more").mkdir()
    (ws.root / "more" / "x1.txt").write_text("7 8\n")
    (ws.root / "more" / "c0.txt").write_text("1 1\n")
    ws.set_params('[sources.more]\npath = "more"')
    ws.edit("pipeline.toml", 'dag = "toydags:dag"', 'dag = "toydags:union_dag"')


def _outputs(ws) -> int:
    stages = json.loads(ws.cli("status", "--json").stdout)["stages"]
    return next(s for s in stages if s["stage"] == "either")["outputs"]


def test_union_stage_covers_clips_of_either_port(toy):
    _setup(toy)
    out = toy.cli("run")
    assert "14 executed" in out.stdout  # either and pick: c0..c5 from raw (c0 from both), x1 from more only
    assert "notice: either c0: clip c0 is on both sides" in out.stdout + out.stderr
    assert _outputs(toy) == 7
    assert "no-op" in toy.cli("run").stdout


def test_union_stage_reruns_only_the_changed_side_and_drops_vanished_clips(toy):
    _setup(toy)
    toy.cli("run")
    (toy.root / "more" / "x1.txt").write_text("9 9\n")
    assert "2 executed" in toy.cli("run").stdout  # x1 in either and pick
    (toy.root / "more" / "x1.txt").unlink()
    toy.cli("run")
    assert _outputs(toy) == 6


def test_expand_units_without_children_stay_up_to_date(toy):
    _setup(toy)
    toy.cli("run")
    stages = json.loads(toy.cli("status", "--json").stdout)["stages"]
    pick = next(s for s in stages if s["stage"] == "pick")
    assert pick["ok"] == 7 and 0 < pick["outputs"] < 7  # some units kept nothing
    assert "no-op" in toy.cli("run").stdout
