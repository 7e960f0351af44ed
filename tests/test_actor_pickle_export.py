"""``motionpipe export actor-pkl`` writes one dataset per pickle: a view that spans several needs
``--source``, a ``--source`` / ``--view`` / ``--split`` that names nothing is refused with the
values that work, and the help text suggests only values that work."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from conftest import motionpipe as mp

from pipeline.workspace import Workspace

SOURCES = {"humanact12": "raw/humanact12", "humanact12_actor": "raw/HumanAct12Poses",
           "uestc": "raw/uestc", "uestc_names": "raw/uestc", "uestc_frames": "raw/uestc", "uestc_classes": "raw/uestc"}


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ws")
    mp("synth", "--out", str(root / "raw"), "--sources", "humanact12", "uestc", "--clips", "6", "--seed", "2")
    toml = ["[run]", 'dag = "sources"', "[executor]", 'kind = "serial"']
    for name, path in SOURCES.items():
        toml += [f"[sources.{name}]", f'path = "{path}"']
    (root / "pipeline.toml").write_text("\n".join(toml) + "\n")
    mp("-C", str(root), "run")
    return root


def _export(ws: Path, out: Path, *args: str, check: bool = False):
    return mp("-C", str(ws), "export", "actor-pkl", "--out", str(out), *args, check=check)


def test_a_view_of_several_datasets_is_refused_without_source(ws, tmp_path):
    sources = {s["meta"]["source"] for s in Workspace.open(ws).read_outputs("actor_samples").values()}
    assert sources == {"humanact12_actor", "uestc"}  # the mix that broke ACTOR's loader (24 vs 18 joints)
    out = tmp_path / "mixed.pkl"
    done = _export(ws, out, "--view", "actor")
    assert done.returncode != 0 and not out.exists()
    assert "holds clips of 2 sources" in done.stderr and "--source" in done.stderr
    assert "humanact12_actor (6 clips)" in done.stderr and "uestc (6 clips)" in done.stderr


def test_each_named_source_gives_a_pickle_of_that_dataset_only(ws, tmp_path):
    samples = Workspace.open(ws).read_outputs("actor_samples")
    for source in ("humanact12_actor", "uestc"):
        out = tmp_path / f"{source}.pkl"
        _export(ws, out, "--view", "actor", "--source", source, check=True)
        data = pickle.loads(out.read_bytes())
        want = [c for c in sorted(samples) if samples[c]["meta"]["source"] == source]
        assert data["y"] == [samples[c]["meta"]["y"] for c in want]
        assert len({j.shape[1] for j in data["joints3D"]}) == 1  # one joint set
    single = tmp_path / "ha12.pkl"
    _export(ws, single, "--view", "actor_humanact12", check=True)  # one dataset: no --source needed
    assert len(pickle.loads(single.read_bytes())["y"]) == 6


def test_a_source_that_names_nothing_lists_the_valid_values(ws, tmp_path):
    done = _export(ws, tmp_path / "x.pkl", "--view", "actor", "--source", "humanact12")
    assert done.returncode != 0
    assert "--source 'humanact12': view 'actor' has no clips from it" in done.stderr
    assert "valid --source values: humanact12_actor (6 clips), uestc (6 clips)" in done.stderr
    assert "DAG first" not in done.stderr


def test_views_and_splits_that_cannot_be_written_name_the_ones_that_can(ws, tmp_path):
    from stages.cli.humanml3d import export_views

    assert export_views("actor-pkl") == ["actor", "actor_babel", "actor_humanact12", "actor_uestc"]
    for view in ("hml263", "dsag", "no_such_view"):
        done = _export(ws, tmp_path / "v.pkl", "--view", view)
        assert done.returncode != 0
        assert f"--view {view!r} is not a view it can write (valid: actor, actor_babel, actor_humanact12, " \
               f"actor_uestc)" in done.stderr
    empty = _export(ws, tmp_path / "b.pkl", "--view", "actor_babel")  # BABEL is not configured here
    assert empty.returncode != 0
    assert "actor_babel_samples had nothing to do (sources amass, babel not configured)" in empty.stderr
    split = _export(ws, tmp_path / "s.pkl", "--view", "actor", "--source", "uestc", "--split", "nope")
    assert split.returncode != 0
    assert "--split 'nope': view 'actor' has no such clips from source 'uestc'" in split.stderr
    assert "(its splits: " in split.stderr


def test_help_suggests_values_that_work(ws, tmp_path):
    from stages.cli.humanml3d import export_views

    text = " ".join(mp("export", "--help").stdout.split())
    assert "humanact12_actor or uestc" in text and "(e.g. humanact12)" not in text
    for view in export_views("shards"):
        assert view in text
    for source in ("humanact12_actor", "uestc"):  # each suggested --source exports
        _export(ws, tmp_path / f"{source}.pkl", "--view", "actor", "--source", source, check=True)
