"""The train_t2mgpt DAG: VQ-VAE -> codes per clip -> code shards -> GPT, cached like any stage, and
``motionpipe sample t2mgpt`` from its checkpoints."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe as mp

from pipeline.workspace import Workspace

TOML = """[run]
dag = "train_t2mgpt"
[executor]
kind = "serial"
[sources.amass]
path = "raw/amass"
[sources.humanact12]
path = "raw/humanact12"
[sources.hml_index]
path = "raw/humanml3d"
[sources.hml_texts]
path = "raw/humanml3d"
[sources.hml_splits_files]
path = "raw/humanml3d"
[params.t2mgpt_vq]
max_steps = 20
batch_size = 8
[params.t2mgpt_gpt]
max_steps = 20
batch_size = 8
"""


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "humanml3d", "--clips", "8", "--seed", "5")
    return root


def workspace(raw: Path, where: Path) -> Path:
    shutil.copytree(raw, where / "raw")
    (where / "pipeline.toml").write_text(TOML)
    return where


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> Path:
    ws = workspace(raw, tmp_path_factory.mktemp("ws"))
    mp("-C", str(ws), "run")
    return ws


def test_every_stage_built_and_an_unchanged_configuration_does_not_retrain(built):
    w = Workspace.open(built)
    vq, gpt = w.read_outputs("t2mgpt_vq")["*"], w.read_outputs("t2mgpt_gpt")["*"]
    assert vq["meta"]["kind"] == "t2mgpt-vq" and vq["meta"]["preset"] == "tiny"
    assert gpt["meta"]["text_encoder"]["name"].startswith("hashing")
    tokens = w.read_outputs("t2mgpt_tokens")
    assert len(tokens) == len(w.read_outputs("hml263_samples"))
    any_clip = tokens[sorted(tokens)[0]]
    assert any_clip["codes"].dtype == np.int64 and len(any_clip["codes"]) == any_clip["meta"]["frames"] // 4
    assert "no-op" in mp("-C", str(built), "run").stdout


def test_a_gpt_setting_retrains_the_gpt_only(built, raw, tmp_path):
    ws = workspace(raw, tmp_path / "ws")
    mp("-C", str(ws), "run")
    (ws / "pipeline.toml").write_text(TOML.replace("[params.t2mgpt_gpt]\nmax_steps = 20", "[params.t2mgpt_gpt]\nmax_steps = 21"))
    done = mp("-C", str(ws), "run")
    out = done.stdout + done.stderr
    assert "[t2mgpt_gpt] done: 1 executed" in out and "[t2mgpt_vq] done: 1 up to date" in out
    # the same configuration in a fresh workspace gives the same checkpoint bytes
    a = Workspace.open(built).read_outputs("t2mgpt_vq").digests
    b = Workspace.open(ws).read_outputs("t2mgpt_vq").digests
    assert a == b


def test_sample_writes_joints_features_and_codes(built, tmp_path):
    out = tmp_path / "walk.npy"
    mp("-C", str(built), "sample", "t2mgpt", "--text", "a person walks forward", "-o", str(out))
    joints = np.load(out)
    codes = np.load(tmp_path / "walk.codes.npy")
    features = np.load(tmp_path / "walk.features.npy")
    assert features.shape == (4 * len(codes), 263) and joints.shape == (4 * len(codes), 22, 3)
    assert np.isfinite(joints).all()
    again = tmp_path / "again.npy"
    mp("-C", str(built), "sample", "t2mgpt", "--text", "a person walks forward", "-o", str(again))
    assert np.array_equal(np.load(again), joints)  # greedy sampling is deterministic
