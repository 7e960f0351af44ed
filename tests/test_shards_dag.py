"""Shards built by the DAGs: the hml263 view from the humanml3d DAG and the actor view from the
sources DAG: byte-identical rebuilds, export + verify, only the changed shard rebuilt, the ACTOR
pickle read back by our own ACTOR reader."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe as mp

from pipeline.workspace import Workspace

HML = {"amass": "raw/amass", "humanact12": "raw/humanact12", "hml_index": "raw/humanml3d",
       "hml_texts": "raw/humanml3d", "hml_splits_files": "raw/humanml3d"}


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "humanml3d", "--clips", "8", "--seed", "5")
    return root


def hml_workspace(raw: Path, where: Path, params: str = "") -> Path:
    shutil.copytree(raw, where / "raw")
    toml = ["[run]", 'dag = "humanml3d"', "[executor]", 'kind = "serial"']
    for name, path in HML.items():
        toml += [f"[sources.{name}]", f'path = "{path}"']
    (where / "pipeline.toml").write_text("\n".join(toml) + "\n" + params)
    return where


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> Path:
    ws = hml_workspace(raw, tmp_path_factory.mktemp("ws"), "[params.hml263_shards]\nsamples_per_shard = 10\n")
    mp("-C", str(ws), "run")
    return ws


def test_shards_per_split_with_the_stored_statistics(built, tmp_path):
    out = tmp_path / "shards"
    mp("-C", str(built), "export", "shards", "--view", "hml263", "--out", str(out))
    manifest = json.loads((out / "shards.json").read_text())
    w = Workspace.open(built)
    samples = w.read_outputs("hml263_samples")
    assert sum(manifest["samples"].values()) == len(samples) == len(w.read_outputs("hml_features"))
    for split, shards in manifest["splits"].items():
        assert all(s["samples"] <= 10 for s in shards) and all(s["path"].startswith(f"{split}/") for s in shards)
    stats = w.read_outputs("hml_stats")["*"]
    np.testing.assert_array_equal(np.load(out / "stats" / "mean.npy"), stats["mean"])
    assert "verified" in mp("-C", str(built), "verify", "--shards", str(out)).stdout
    from stages.shards.torch_data import ShardMapDataset

    data = ShardMapDataset(out, "train", window="view", normalize="t2m")
    assert (data.window, data.unit_length) == (64, 4)  # the view's declared T2M-GPT defaults
    item = data[0]
    assert item["motion"].shape[0] == min(64, item["json"]["length"] // 4 * 4)


def test_two_fresh_builds_give_identical_shard_bytes(built, raw, tmp_path):
    other = hml_workspace(raw, tmp_path / "again", "[params.hml263_shards]\nsamples_per_shard = 10\n")
    mp("-C", str(other), "run")
    a, b = tmp_path / "a", tmp_path / "b"
    mp("-C", str(built), "export", "shards", "--view", "hml263", "--out", str(a))
    mp("-C", str(other), "export", "shards", "--view", "hml263", "--out", str(b))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def test_a_corrupted_export_fails_verify_naming_the_shard(built, tmp_path):
    out = tmp_path / "bad"
    mp("-C", str(built), "export", "shards", "--view", "hml263", "--out", str(out))
    shard = sorted(out.rglob("*.tar"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    bad = mp("-C", str(tmp_path), "verify", "--shards", str(out), check=False)  # no workspace: shards only
    assert bad.returncode == 1 and shard.name in bad.stdout


def test_a_changed_caption_rebuilds_only_its_shard(raw, tmp_path):
    ws = hml_workspace(raw, tmp_path / "inc", "[params.hml263_shards]\nsamples_per_shard = 4\n")
    mp("-C", str(ws), "run")
    text = sorted((ws / "raw" / "humanml3d" / "texts").glob("*.txt"))[0]
    text.write_text(text.read_text().replace("#", " again#", 1))
    out = mp("-C", str(ws), "run")
    line = next(x for x in (out.stdout + out.stderr).splitlines() if x.startswith("[hml263_shards] done:"))
    assert " 1 executed" in line, line


def test_actor_view_and_the_actor_pickle_round_trip(tmp_path):
    from stages.readers.humanact12 import HumanAct12Poses

    root = tmp_path / "raw"
    mp("synth", "--out", str(root), "--sources", "humanact12", "uestc", "--clips", "6", "--seed", "2")
    toml = ["[run]", 'dag = "sources"', "[executor]", 'kind = "serial"']
    for name, path in {"ntu": "raw/none", "humanact12": "raw/humanact12", "humanact12_actor": "raw/HumanAct12Poses",
                       "uestc": "raw/uestc", "uestc_names": "raw/uestc", "uestc_frames": "raw/uestc",
                       "uestc_classes": "raw/uestc"}.items():
        toml += [f"[sources.{name}]", f'path = "{path}"']
    (root / "none").mkdir()
    (tmp_path / "pipeline.toml").write_text("\n".join(toml) + "\n")
    mp("-C", str(tmp_path), "run")
    samples = Workspace.open(tmp_path).read_outputs("actor_samples")
    sample = samples[sorted(samples)[0]]
    assert sample["rot6d"].shape[1:] == (24, 6) and "rows" in sample["meta"]["rot6d"]
    np.testing.assert_array_equal(sample["translation"][0], 0.0)
    pkl = tmp_path / "humanact12poses.pkl"
    mp("-C", str(tmp_path), "export", "actor-pkl", "--view", "actor", "--source", "humanact12_actor", "--out", str(pkl))
    data = pickle.loads(pkl.read_bytes())
    assert set(data) == {"poses", "joints3D", "y"} and len(data["y"]) == 6
    back = list(HumanAct12Poses(pkl))
    assert len(back) == 6
    original = Workspace.open(tmp_path).read_outputs("humanact12_actor_clips")
    first = original[sorted(original)[0]]
    np.testing.assert_allclose(back[0].joints[0], first["joints"][0], atol=1e-6)
