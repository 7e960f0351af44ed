"""The humanml3d DAG on synthetic AMASS + HumanAct12 + HumanML3D index: features per clip,
statistics as the reference computes them, export to the HumanML3D layout and its validation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe

from pipeline.stage import GLOBAL_UNIT
from pipeline.workspace import Workspace

SOURCES = {"amass": "raw/amass", "humanact12": "raw/humanact12", "hml_index": "raw/humanml3d",
           "hml_texts": "raw/humanml3d", "hml_splits_files": "raw/humanml3d"}


mp = motionpipe


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "humanml3d", "--clips", "8", "--seed", "11")
    return root


def make_workspace(raw: Path, where: Path) -> Path:
    shutil.copytree(raw, where / "raw")
    toml = ["[run]", 'dag = "humanml3d"', "[executor]", 'kind = "serial"']
    for name, path in SOURCES.items():
        toml += [f"[sources.{name}]", f'path = "{path}"']
    (where / "pipeline.toml").write_text("\n".join(toml) + "\n")
    return where


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> Path:
    ws = make_workspace(raw, tmp_path_factory.mktemp("ws"))
    mp("-C", str(ws), "run")
    return ws


def test_features_for_every_clip_and_its_mirror(built, raw):
    from stages.features.hml263 import hml263_features

    ws = Workspace.open(built)
    rows = (raw / "humanml3d" / "index.csv").read_text().strip().splitlines()[1:]
    features = ws.read_outputs("hml_features")
    joints = ws.read_outputs("humanml3d_joints")
    assert len(features) == 2 * len(rows) and set(features) == set(joints)
    clip_id = sorted(features)[0]
    clip = joints[clip_id]
    expected = hml263_features(clip["joints"][0, :, :22].astype(np.float64))
    np.testing.assert_array_equal(features[clip_id]["features"], expected)
    assert features[clip_id]["features"].shape == (clip["joints"].shape[1] - 1, 263)
    assert features[clip_id]["joints"].shape == (clip["joints"].shape[1] - 1, 22, 3)


def test_statistics_are_float64_over_sorted_clips_with_group_averaged_std(built):
    from stages.steps.humanml3d_features import FEAT_BIAS_GROUPS, STD_GROUPS

    ws = Workspace.open(built)
    features = ws.read_outputs("hml_features")
    rows = np.concatenate([features[c]["features"].astype(np.float64) for c in features])
    stats = ws.read_outputs("hml_stats")[GLOBAL_UNIT]
    np.testing.assert_allclose(stats["mean"], rows.mean(axis=0).astype(np.float32), rtol=1e-6, atol=1e-7)
    std = rows.std(axis=0)
    for lo, hi in STD_GROUPS:
        assert np.all(stats["std"][lo:hi] == stats["std"][lo])  # one value per group
        np.testing.assert_allclose(stats["std"][lo], std[lo:hi].mean(), rtol=1e-5)
    t2m = ws.read_outputs("hml_stats_t2m")[GLOBAL_UNIT]
    ratio = stats["std"].astype(np.float64) / t2m["std"]
    biased = np.zeros(263, dtype=bool)
    for lo, hi in FEAT_BIAS_GROUPS:
        biased[lo:hi] = True
    np.testing.assert_allclose(ratio[biased], 5.0, rtol=1e-6)
    np.testing.assert_allclose(ratio[~biased], 1.0, rtol=1e-6)
    np.testing.assert_array_equal(t2m["mean"], stats["mean"])


def test_mean_std_merge_equals_one_pass_numpy():
    from stages.steps.humanml3d_features import mean_std

    rng = np.random.default_rng(3)
    parts = [(f"c{i}", rng.normal(size=(n, 263)).astype(np.float32)) for i, n in enumerate((5, 40, 1, 17))]
    parts.append(("nan", np.full((3, 263), np.nan, dtype=np.float32)))
    mean, std, rows, skipped = mean_std(parts)
    allrows = np.concatenate([p for _, p in parts[:-1]]).astype(np.float64)
    np.testing.assert_allclose(mean, allrows.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(std, allrows.std(axis=0), atol=1e-12)
    assert rows == 63 and skipped == ["nan"]


def test_statistics_rerun_only_when_features_change(raw, tmp_path):
    ws = make_workspace(raw, tmp_path)
    mp("-C", str(ws), "run")
    text = sorted((ws / "raw" / "humanml3d" / "texts").glob("0*.txt"))[0]
    text.write_text("a person walks in a circle.#a/DET person/NOUN walk/VERB in/ADP a/DET circle/NOUN#0.0#0.0\n")
    run = mp("-C", str(ws), "run")
    log = run.stdout + run.stderr
    assert "[hml_features] done: 1 executed" in log  # the clip record changed ...
    assert "[hml_stats]" not in log or "[hml_stats] done: 1 up to date" in log  # ... its features did not


def test_export_is_deterministic_and_validates(built, tmp_path):
    out1, out2 = tmp_path / "a", tmp_path / "b"
    mp("-C", str(built), "export", "hml3d", "--out", str(out1))
    mp("-C", str(built), "export", "hml3d", "--out", str(out2))
    files = sorted(p.relative_to(out1).as_posix() for p in out1.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(out2).as_posix() for p in out2.rglob("*") if p.is_file())
    for rel in files:
        assert (out1 / rel).read_bytes() == (out2 / rel).read_bytes(), rel
    for name in ("Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "train_val.txt", "all.txt"):
        assert (out1 / name).is_file(), name
    ids = (out1 / "all.txt").read_text().split("\n")[:-1]
    assert ids == sorted(ids) and all((out1 / "new_joint_vecs" / f"{i}.npy").is_file() for i in ids)
    check = mp("validate", "hml3d", str(out1), check=False)
    assert check.returncode == 0, check.stdout
    (out1 / "new_joints" / f"{ids[0]}.npy").unlink()
    broken = mp("validate", "hml3d", str(out1), check=False)
    assert broken.returncode == 1 and ids[0] in broken.stdout


def test_features_cli_round_trip(tmp_path):
    from stages.synth import motion as mo

    m = mo.generate("walk", 60, fps=20.0, seed=1)
    joints = tmp_path / "j.npy"
    np.save(joints, m.joints[0, :, :22].astype(np.float64))
    mp("features", "hml263", str(joints), "-o", str(tmp_path / "f.npy"))
    mp("features", "hml263", str(joints), "-o", str(tmp_path / "g.npy"), "--fixed")
    f, g = np.load(tmp_path / "f.npy"), np.load(tmp_path / "g.npy")
    assert f.shape == g.shape == (59, 263) and f.dtype == np.float32 and not np.array_equal(f, g)
    mp("features", "recover", str(tmp_path / "f.npy"), "-o", str(tmp_path / "r.npy"))
    assert np.load(tmp_path / "r.npy").shape == (59, 22, 3)
    np.save(tmp_path / "one.npy", m.joints[0, :1, :22])
    bad = mp("features", "hml263", str(tmp_path / "one.npy"), "-o", str(tmp_path / "x.npy"), check=False)
    assert bad.returncode == 2 and "at least 2 frames" in bad.stderr and "Traceback" not in bad.stderr
    wrong = mp("features", "hml263", str(tmp_path / "f.npy"), "-o", str(tmp_path / "x.npy"), check=False)
    assert wrong.returncode == 2 and "(T, 22, 3)" in wrong.stderr
