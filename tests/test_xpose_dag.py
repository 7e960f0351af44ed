"""The ntu_xpose and humanact12_xpose DAGs on synthetic ExPose + Kinect data: bad inputs
quarantined with their reasons, swapped persons put back in order, the DSAG / ACTOR layouts,
the h5 export, released mode refusing an unstable batch, rebuild determinism and incrementality."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe

from pipeline.workspace import Workspace

NTU_TOML = """[run]
dag = "ntu_xpose"
[executor]
kind = "serial"
[sources.ntu]
path = "raw/xpose/ntu"
[sources.expose]
path = "raw/xpose/expose"
[params.ntu_xpose_sequence]
classes = "all"
"""
HA12_TOML = """[run]
dag = "humanact12_xpose"
[executor]
kind = "serial"
[sources.humanact12]
path = "raw/xpose/humanact12"
[sources.expose_humanact12]
path = "raw/xpose/expose_humanact12"
"""


mp = motionpipe


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "xpose", "--clips", "12", "--seed", "3", "--quirks")
    return root


def workspace(raw: Path, where: Path, toml: str = NTU_TOML) -> Path:
    shutil.copytree(raw, where / "raw")
    (where / "pipeline.toml").write_text(toml)
    return where


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    ws = workspace(raw, tmp_path_factory.mktemp("ws"))
    return ws, mp("-C", str(ws), "run", check=False)


def _truth(raw: Path):
    t = np.load(raw / "xpose" / "truth" / "xpose_truth.npz")
    return t, json.loads(str(t["meta"]))


def test_bad_inputs_are_quarantined_with_their_reasons(built, raw):
    ws, run = built
    assert run.returncode == 1  # the quirks fail; the rest is built
    rows = json.loads(mp("-C", str(ws), "quarantine", "list", "--json").stdout)
    reasons = {r["clip"]: r["message"] for r in rows}
    _, meta = _truth(raw)
    q = meta["quirks"]
    assert "NaN pose" in reasons[q["nan_pose"]]
    assert "gaps at stride 4" in reasons[q["gap"]]
    assert "no Kinect .skeleton file" in reasons[q["missing_kinect"]]
    assert "two-person class" in reasons[q["one_person"]] and "only 1 person" in reasons[q["one_person"]]
    assert len(Workspace.open(ws).read_outputs("ntu_xpose_dsag")) == len(Workspace.open(ws).read_outputs("ntu_xpose_sequence"))


def _geodesic(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean angle (degrees) per frame between (n, J, 3, 3) rotation sets."""
    cos = (np.einsum("...ij,...ij->...", a, b) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1))).mean(axis=-1)


def test_swapped_persons_are_put_back_in_kinect_order(built, raw):
    ws, _ = built
    truth, meta = _truth(raw)
    seqs = Workspace.open(ws).read_outputs("ntu_xpose_sequence")
    checked = 0
    for clip in seqs:
        rec = seqs[clip]
        if not rec["meta"]["two_person"] or not truth[f"{clip}.swapped"].any():
            continue
        n = rec["meta"]["frames"]
        clean = truth[f"{clip}.rotations"][:n]  # (n, 2, 52, 3, 3) by true person
        got = rec["rotations"][:n]
        right = _geodesic(got[:, 0, 1:22], clean[:, 0, 1:22]) + _geodesic(got[:, 1, 1:22], clean[:, 1, 1:22])
        wrong = _geodesic(got[:, 0, 1:22], clean[:, 1, 1:22]) + _geodesic(got[:, 1, 1:22], clean[:, 0, 1:22])
        distinct = np.abs(wrong - right) > 1.0  # frames where the two persons' poses differ
        assert distinct.sum() >= 4 and (right[distinct] < wrong[distinct]).all(), (clip, right, wrong)
        assert rec["meta"]["pairing"]["swapped_frames"] == int(truth[f"{clip}.swapped"][:n].sum())
        checked += 1
    assert checked >= 1


def test_dsag_and_actor_layouts(built):
    ws, _ = built
    w = Workspace.open(ws)
    dsag, actor = w.read_outputs("ntu_xpose_dsag"), w.read_outputs("ntu_xpose_actor")
    clip = sorted(dsag)[0]
    d = dsag[clip]
    assert d["x"].shape == (64, 2, 52, 3) and d["rot6d"].shape == (64, 2, 52, 6)
    assert d["meta"]["rot6d"] == "interleaved_columns" and d["meta"]["label_space"]["space"] == "ntu1"
    assert d["meta"]["label"] == d["meta"]["action"]  # the NTU id, 1-based, as DSAG's pose.py reads it
    assert d["meta"]["split"] in ("train", "test") and d["meta"]["frame"] == "kinect_camera"
    n = d["meta"]["frames"]
    assert d["mask"][:n, 0].all() and not d["mask"][n:].any()
    a = actor[clip]
    assert a["poses"].shape == (n, 156) and np.allclose(a["joints3D"][0, 0] - d["x"][0, 0, 0], 0, atol=1e-4)
    assert a["meta"]["y"] == d["meta"]["action"] - 1 and a["meta"]["label_space"]["space"] == "ntu0"  # ACTOR: 0-based


def test_report_logs_the_pairing_agreement(built):
    ws, run = built
    assert "person pairing: the facing rule agrees with the position rule" in run.stdout + run.stderr
    report = Workspace.open(ws).read_outputs("ntu_xpose_report")["*"]
    assert report["two_person_samples"] >= 1 and 0.0 <= report["pairing_agreement"] <= 1.0


def test_two_fresh_builds_are_byte_identical_and_verify_rebuild_agrees(built, raw, tmp_path):
    ws, _ = built
    other = workspace(raw, tmp_path / "again")
    mp("-C", str(other), "run", check=False)
    for stage in ("ntu_xpose_sequence", "ntu_xpose_refined", "ntu_xpose_dsag", "ntu_xpose_finger_axes"):
        a, b = Workspace.open(ws).read_outputs(stage), Workspace.open(other).read_outputs(stage)
        assert a.digests == b.digests, stage
    mp("-C", str(ws), "export", "dsag-h5", "--out", str(tmp_path / "a.h5"))
    mp("-C", str(other), "export", "dsag-h5", "--out", str(tmp_path / "b.h5"))
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()
    out = mp("-C", str(ws), "verify", "--rebuild", "--sample", "2").stdout
    assert "identical bytes" in out


def test_dsag_view_shards_read_back(built, tmp_path):
    from stages.shards.torch_data import ShardMapDataset

    ws, _ = built
    mp("-C", str(ws), "export", "shards", "--view", "dsag", "--out", str(tmp_path / "dsag"))
    dsag = Workspace.open(ws).read_outputs("ntu_xpose_dsag")
    data = ShardMapDataset(tmp_path / "dsag", None)
    assert len(data) == len(dsag)
    item = data[0]
    want = dsag[item["__key__"]]
    np.testing.assert_array_equal(item["rot6d"].numpy(), want["rot6d"][:item["length"]])
    assert item["json"]["rot6d"].startswith("interleaved_columns")


def test_dsag_h5_has_the_keys_pose_py_reads(built, tmp_path):
    import h5py

    ws, _ = built
    mp("-C", str(ws), "export", "dsag-h5", "--out", str(tmp_path / "x.h5"))
    with h5py.File(tmp_path / "x.h5") as f:
        for key in ("x", "pose", "mean_pose", "y", "root"):
            assert key in f and f"test_{key}" in f
        n = f["x"].shape[0] + f["test_x"].shape[0]
        for prefix in ("", "test_"):
            assert f[f"{prefix}pose"].shape[1:] == (64, 2, 52, 3, 3)
            assert f[f"{prefix}mean_pose"].shape[1:] == (2, 52, 3)
        assert f["x"].shape[0] > 0 and f["test_x"].shape[0] > 0  # synthetic S002 trains, S001 tests
        assert json.loads(f.attrs["label_space"])["space"] == "ntu1"
    assert n == len(Workspace.open(ws).read_outputs("ntu_xpose_dsag"))
    again = mp("-C", str(ws), "export", "dsag-h5", "--out", str(tmp_path / "x.h5"), check=False)
    assert again.returncode != 0 and "--overwrite" in again.stdout + again.stderr


def test_one_changed_detection_reruns_only_its_sample_upstream_of_the_dataset_axes(built, raw, tmp_path):
    ws = workspace(raw, tmp_path / "inc")
    mp("-C", str(ws), "run", check=False)
    seqs = sorted(Workspace.open(ws).read_outputs("ntu_xpose_sequence"))
    target = seqs[0]
    npz = sorted((ws / "raw" / "xpose" / "expose" / target).rglob("*_params.npz"))[0]
    data = dict(np.load(npz))
    turn = np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]], np.float32)
    data["body_pose"] = (data["body_pose"] @ turn).astype(np.float32)  # one frame of one person moves
    np.savez_compressed(npz, **data)
    plan = json.loads(mp("-C", str(ws), "plan", "--json").stdout)
    stale = {(r["stage"], r["clip"]) for r in plan if r["state"] == "stale"}
    assert {c for s, c in stale if s == "ntu_expose_npz"} == {target}
    done = mp("-C", str(ws), "run", check=False)
    out = done.stdout + done.stderr
    for stage in ("ntu_expose_npz", "ntu_xpose_sequence", "ntu_xpose_smoothed"):
        line = next(x for x in out.splitlines() if x.startswith(f"[{stage}] done:"))
        assert " 1 executed" in line, line  # only the changed sample
    # The dataset-wide finger axes changed, so every refined clip follows: expected, and no more.
    line = next(x for x in out.splitlines() if x.startswith("[ntu_xpose_refined] done:"))
    assert "executed" in line


def test_released_mode_refuses_a_batch_that_would_diverge(raw, tmp_path):
    ws = workspace(raw, tmp_path / "released", NTU_TOML + "[params.ntu_xpose_batches]\nbatch_size = 100\n"
                   "[params.ntu_xpose_smoothed]\nmode = \"released\"\n")
    mp("-C", str(ws), "run", check=False)
    rows = json.loads(mp("-C", str(ws), "quarantine", "list", "--json").stdout)
    smoothing = [r for r in rows if r["stage"] == "ntu_xpose_smoothed"]
    assert smoothing and all("diverge" in r["message"] for r in smoothing)


def test_humanact12_xpose_dag(raw, tmp_path):
    ws = workspace(raw, tmp_path / "ha12", HA12_TOML)
    mp("-C", str(ws), "run")
    w = Workspace.open(ws)
    dsag = w.read_outputs("ha12_xpose_dsag")
    assert len(dsag) >= 1
    d = dsag[sorted(dsag)[0]]
    assert not d["mask"][:, 1].any() and d["meta"]["dataset"] == "humanact12"
    assert d["meta"]["label_space"]["space"] == "coarse1"
    coarse = next(lab for lab in d["meta"]["labels"] if lab["space"] == "humanact12_coarse")
    assert d["meta"]["label"] == coarse["id"] + 1 and 1 <= d["meta"]["label"] <= 12  # 1-based for DSAG's loader
    again = workspace(raw, tmp_path / "ha12_again", HA12_TOML)
    mp("-C", str(again), "run")
    for stage in ("ha12_xpose_sequence", "ha12_xpose_refined", "ha12_xpose_dsag", "ha12_xpose_actor"):
        assert w.read_outputs(stage).digests == Workspace.open(again).read_outputs(stage).digests, stage


def test_rest_skeletons_come_from_an_smplx_model_and_the_persons_betas(raw, tmp_path):
    from synthetic_body_model import write_synthetic_model

    from stages.body.models import default_rest_joints

    ws = workspace(raw, tmp_path / "smplx", NTU_TOML + "[sources.body_models]\npath = \"models\"\n")
    write_synthetic_model(ws / "models", "smplx", num_betas=10)
    mp("-C", str(ws), "run", check=False)
    dsag = Workspace.open(ws).read_outputs("ntu_xpose_dsag")
    rec = dsag[sorted(dsag)[0]]
    assert "SMPL-X model rest joints" in rec["meta"]["rest"]
    assert not np.allclose(rec["mean_pose"][0], default_rest_joints("smplh52"), atol=1e-3)
    two = [dsag[c] for c in dsag if dsag[c]["meta"]["two_person"]]
    assert two and not np.allclose(two[0]["mean_pose"][0], two[0]["mean_pose"][1])  # per-person betas


def test_released_modes_run_per_clip_exactly_as_one_batch(raw, tmp_path):
    """With a step the release survives (lr 0.5 over the batch of kept samples), released smoothing
    and batch-scope released fingers through the DAG equal the functions on the whole batch."""
    from stages.xpose.fingers import refine_fingers
    from stages.xpose.smoothing import smooth

    ws = workspace(raw, tmp_path / "released_ok", NTU_TOML + "[params.ntu_xpose_batches]\nbatch_size = 100\n"
                   "[params.ntu_xpose_smoothed]\nmode = \"released\"\nlr = 0.5\n"
                   "[params.ntu_xpose_finger_axes]\nmode = \"released\"\nscope = \"batch\"\n")
    mp("-C", str(ws), "run", check=False)
    w = Workspace.open(ws)
    seqs, smoothed, refined = (w.read_outputs(f"ntu_xpose_{s}") for s in ("sequence", "smoothed", "refined"))
    clips = sorted(seqs)
    assert clips and sorted(refined) == clips
    # Person slot 0 of every sample is one release batch of len(clips) sequences.
    R = np.stack([seqs[c]["rotations"][:, 0] for c in clips])
    V = np.stack([seqs[c]["valid"][:, 0] for c in clips])
    R = np.where(V[..., None, None, None], R, 0.0).astype(np.float32)
    whole = smooth(R, mode="released", lr=0.5).rotmats
    for i, c in enumerate(clips):
        np.testing.assert_array_equal(smoothed[c]["rotations"][:, 0], whole[i])
    fingers = refine_fingers(whole, V, mode="released", scope="batch")
    for i, c in enumerate(clips):
        np.testing.assert_allclose(refined[c]["rotations"][:, 0], fingers.rotmats[i], atol=2e-6)
