"""The train_umcvae and train_dsag DAGs (tiny presets, a few steps) and sampling from their stages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import motionpipe as mp

from pipeline.workspace import Workspace

UMCVAE_TOML = """[run]
dag = "train_umcvae"
[executor]
kind = "serial"
[sources.humanact12]
path = "raw/humanact12"
[sources.humanact12_actor]
path = "raw/HumanAct12Poses"
[sources.uestc]
path = "raw/uestc"
[sources.uestc_names]
path = "raw/uestc"
[sources.uestc_frames]
path = "raw/uestc"
[sources.uestc_classes]
path = "raw/uestc"
[params.umcvae_humanact12]
max_steps = 10
batch_size = 4
[params.umcvae_uestc]
max_steps = 10
batch_size = 4
lambda_kl = 1e-6
[params.recognizer_humanact12]
max_steps = 10
[params.recognizer_uestc]
max_steps = 10
"""

DSAG_TOML = """[run]
dag = "train_dsag"
[executor]
kind = "serial"
[sources.ntu]
path = "raw/xpose/ntu"
[sources.expose]
path = "raw/xpose/expose"
[params.ntu_xpose_sequence]
classes = "all"
[params.dsag_ntu]
max_steps = 5
batch_size = 2
[params.recognizer_ntu]
max_steps = 10
"""


def test_train_umcvae_dag_keeps_the_film_bank_and_samples(tmp_path: Path):
    from stages.training.records import record_extras

    mp("synth", "--out", str(tmp_path / "raw"), "--sources", "humanact12", "uestc", "--clips", "8", "--seed", "2")
    (tmp_path / "pipeline.toml").write_text(UMCVAE_TOML)
    mp("-C", str(tmp_path), "run")
    record = Workspace.open(tmp_path).read_outputs("umcvae_humanact12")["*"]
    bank = record_extras(record)["bank"]
    assert record["meta"]["kind"] == "umcvae" and bank["gamma"].shape[0] == len(bank["keys"]) > 0
    assert "no-op" in mp("-C", str(tmp_path), "run").stdout
    assert dict(Workspace.open(tmp_path).read_outputs("umcvae_babel")) == {}  # BABEL not configured
    refused = mp("-C", str(tmp_path), "sample", "umcvae", "--stage", "umcvae_babel", "--action", "0",
                 "-o", str(tmp_path / "b.npy"), check=False)
    assert refused.returncode != 0
    assert ("stage 'umcvae_babel' trained nothing: nothing to do (sources amass, babel not configured)"
            in refused.stderr)
    label = int(bank["labels"][0])
    out = tmp_path / "s.npy"
    mp("-C", str(tmp_path), "sample", "umcvae", "--action", str(label), "-o", str(out))
    joints = np.load(out)
    assert joints.ndim == 3 and joints.shape[1:] == (24, 3) and np.isfinite(joints).all()
    names = {lab["name"]: lab["id"] for smp in Workspace.open(tmp_path).read_outputs("actor_humanact12_samples").values()
             for lab in smp["meta"]["labels"]}
    name = next(n for n, i in names.items() if i == label)
    by_name = tmp_path / "n.npy"
    mp("-C", str(tmp_path), "sample", "umcvae", "--action", name, "-o", str(by_name))
    assert np.array_equal(np.load(by_name), joints)  # the same class, the same seed
    unknown = mp("-C", str(tmp_path), "sample", "umcvae", "--action", "no_such_class", "-o", str(by_name), check=False)
    assert unknown.returncode != 0 and "no class named" in unknown.stderr
    mixed = tmp_path / "m.npy"
    mp("-C", str(tmp_path), "sample", "umcvae", "--action", str(label), "--interpolate", "0", "0",
       "--weights", "1", "0", "-o", str(mixed))
    assert np.load(mixed).shape == joints.shape


def test_train_dsag_dag_trains_on_ntu_xpose_and_samples_two_persons(tmp_path: Path):
    mp("synth", "--out", str(tmp_path / "raw"), "--sources", "expose", "--clips", "12", "--seed", "3")
    (tmp_path / "pipeline.toml").write_text(DSAG_TOML)
    mp("-C", str(tmp_path), "run")  # HumanAct12-Xpose is not configured here: its trainer is skipped
    record = Workspace.open(tmp_path).read_outputs("dsag_ntu")["*"]
    assert record["meta"]["kind"] == "dsag" and record["meta"]["preset"] == "tiny"
    labels = sorted({s["meta"]["label"] for s in Workspace.open(tmp_path).read_outputs("ntu_xpose_dsag").values()})
    out = tmp_path / "d.npy"
    mp("-C", str(tmp_path), "sample", "dsag", "--action", str(labels[0]), "-o", str(out))
    joints = np.load(out)
    assert joints.shape[1:] == (2, 52, 3) and 1 <= joints.shape[0] <= 64 and np.isfinite(joints).all()


def test_babel_segments_view_trains_umcvae(tmp_path: Path):
    mp("synth", "--out", str(tmp_path / "raw"), "--sources", "amass", "babel", "--clips", "6", "--seed", "4")
    toml = ["[run]", 'dag = "train_umcvae"', "[executor]", 'kind = "serial"']
    for name, path in {"amass": "amass", "babel": "babel/babel_v1.0_release", "babel_labels": "babel"}.items():
        toml += [f"[sources.{name}]", f'path = "raw/{path}"']
    toml += ["[params.umcvae_babel]", "max_steps = 5", "batch_size = 4", "[params.recognizer_babel]", "max_steps = 5"]
    (tmp_path / "pipeline.toml").write_text("\n".join(toml) + "\n")
    mp("-C", str(tmp_path), "run")  # HumanAct12 / UESTC are not configured: their trainers have nothing to do
    w = Workspace.open(tmp_path)
    samples = w.read_outputs("actor_babel_samples")
    assert samples and all(s["meta"]["label_space"].startswith("babel") for s in samples.values())
    first = samples[sorted(samples)[0]]
    assert first["rot6d"].shape[1:] == (24, 6) and first["meta"]["fps"] == 30.0
    np.testing.assert_allclose(first["rot6d"][:, 22:], np.tile([1, 0, 0, 0, 1, 0], (len(first["rot6d"]), 2, 1)))
    record = w.read_outputs("umcvae_babel")["*"]
    assert record["meta"].get("skipped") is None and record["meta"]["kind"] == "umcvae"
