"""Release-shaped synthetic ExPose outputs (stages/synth/xpose_release.py): which samples get
detections, per-sample counts and consistency with the Kinect files of synth_ntu_release, the
repo's ExPose reader, bytes equal to write_detection's, determinism, and the ntu_xpose DAG."""

from __future__ import annotations

import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe as mp

from stages.readers.expose import KINECT_TO_EXPOSE, read_detection, read_sample_folder
from stages.readers.ntu import parse_skeleton_bytes
from stages.synth import ntu_release as nr
from stages.synth import xpose_release as xr
from stages.synth.expose_writer import params_arrays, write_detection

SCALE, SEED = 0.003, 1
TOML = """[run]
dag = "ntu_xpose"
[executor]
kind = "serial"
[sources.ntu]
path = "raw/ntu"
[sources.expose]
path = "raw/xpose/expose"
[params.ntu_xpose_sequence]
classes = "all"
"""


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    """A workspace whose raw/ holds synth_ntu_release + synth_expose_release at SCALE, SEED."""
    root = tmp_path_factory.mktemp("xpose_release")
    nr.synth_ntu_release(root / "raw", SCALE, SEED)
    summary = xr.synth_expose_release(root / "raw", SCALE, SEED)
    (root / "summary.json").write_text(json.dumps(summary))
    (root / "pipeline.toml").write_text(TOML)
    return root


def _kinect(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(T, P, 25, 3) joints and (T, P, 25, 2) colour pixels of a synthetic file (every body in every frame)."""
    f = parse_skeleton_bytes(path.read_bytes(), path.name)
    P = int(f.body_counts.max())
    assert (f.body_counts == P).all()
    xyz = np.zeros((f.n_frames, P, 25, 3))
    xy = np.zeros((f.n_frames, P, 25, 2))
    xyz[f.frame, f.slot] = f.xyz
    xy[f.frame, f.slot] = f.color_xy
    return xyz, xy


def test_only_front_views_of_ntu60_among_the_written_names_get_outputs(ws):
    names, missing = nr.chosen_samples(SCALE, SEED)
    want = {n for n in names if (int(n[5:8]), int(n[13:16])) in {(3, 1), (2, 2)} and 1 <= int(n[-3:]) <= 60}
    folder = ws / "raw" / "xpose" / "expose"
    got = {p.name for p in folder.iterdir()}
    assert got == want == {n for _i, n in xr.front_samples(SCALE, SEED)}
    assert not got & set(missing)  # no ExPose outputs without a Kinect file
    assert all((ws / "raw" / "ntu" / f"{n}.skeleton").is_file() for n in got)
    assert any(int(n[-3:]) >= 50 for n in got) and any(int(n[-3:]) < 50 for n in got)  # both kinds present
    summary = json.loads((ws / "summary.json").read_text())
    files = sorted(folder.rglob("*_params.npz"))
    assert summary["samples"] == len(got) and summary["files"] == len(files)
    assert summary["bytes"] == sum(f.stat().st_size for f in files)


def test_detections_match_the_kinect_file_and_read_back(ws):
    folder = ws / "raw" / "xpose" / "expose"
    for sample_dir in sorted(folder.iterdir()):
        name = sample_dir.name
        xyz, xy = _kinect(ws / "raw" / "ntu" / f"{name}.skeleton")
        T, P = xyz.shape[:2]
        assert P == (2 if int(name[-3:]) in nr.MUTUAL else 1)
        files = sorted(sample_dir.glob("*/*_params.npz"))
        assert len(files) == math.ceil(T / xr.STRIDE) * P
        s = read_sample_folder(sample_dir)
        assert s.sample == name and not s.notes
        np.testing.assert_array_equal(s.frame_ids, np.arange(0, T, xr.STRIDE))
        assert s.present[:, :P].all() and not s.present[:, P:].any()
        assert np.isfinite(s.rotations[:, :P]).all()
        # each detection sits on one Kinect body, a different one per slot: pelvis = SpineBase in the
        # ExPose camera frame (1 cm noise), box centre = its colour pixel (2 px noise)
        pix = xy[s.frame_ids, :, 0]  # (F, P, 2)
        pelvis = xyz[s.frame_ids, :, 0] @ KINECT_TO_EXPOSE.T  # (F, P, 3)
        rows = np.arange(len(s.frame_ids))[:, None]
        dist = np.linalg.norm(s.joints_cam[:, :P, None] - pelvis[:, None], axis=-1)  # (F, slot, body)
        body = dist.argmin(axis=2)
        assert dist.min(axis=2).max() < 0.06, name
        assert (np.sort(body, axis=1) == np.arange(P)).all(), name
        assert np.linalg.norm(s.center_px[:, :P] - pix[rows, body], axis=-1).max() < 12.0, name


def test_deflated_files_are_what_write_detection_writes_and_hold_the_stored_files_arrays(ws, tmp_path):
    stored = ws / "raw" / "xpose" / "expose"
    deflated = Path(xr.synth_expose_release(tmp_path / "deflated", SCALE, SEED, deflate=True)["folder"])
    files = sorted(p.relative_to(stored) for p in stored.rglob("*_params.npz"))
    assert files == sorted(p.relative_to(deflated) for p in deflated.rglob("*_params.npz"))
    for rel in files[:: max(1, len(files) // 40)]:
        with np.load(stored / rel) as zs, np.load(deflated / rel) as zd:
            assert zs.files == zd.files == list(xr.MEMBERS)
            arrays = {k: zd[k] for k in zd.files}
            for k in zs.files:
                np.testing.assert_array_equal(zs[k], arrays[k])
        assert str(arrays["fname"]) == rel.name[:-len("_params.npz")]
        assert arrays["vertices"].shape == (10475, 3) and arrays["joints"].shape == (22, 3)
        assert (stored / rel).stat().st_size > (deflated / rel).stat().st_size
        stem, k = rel.parent.name.rsplit("_", 1)
        ref = params_arrays("", **{key: arrays[key] for key in xr.VARIABLE_SHAPES})
        out = write_detection(tmp_path / "ref", stem, int(k), ref)
        assert (tmp_path / "ref" / out).read_bytes() == (deflated / rel).read_bytes(), rel
        assert read_detection(stored / rel)["fname"] == read_detection(deflated / rel)["fname"]


def test_the_stored_template_equals_the_general_writer():
    rng = np.random.default_rng(0)
    for name in ("S001C003P001R001A001_00000_000", "S017C002P040R002A059_00296_149", "X_1_2"):
        arrays = {k: rng.normal(size=s).astype(np.float32).tobytes() for k, s in xr.VARIABLE_SHAPES.items()}
        assert xr._stored_npz(name, arrays) == xr.detection_npz(name, arrays, deflate=False)
        with np.load(io.BytesIO(xr._stored_npz(name, arrays))) as z:
            assert str(z["fname"]) == name
            np.testing.assert_array_equal(z["body_pose"].tobytes(), arrays["body_pose"])


def test_deterministic_and_every_file_distinct(ws, tmp_path):
    first = _digests(ws / "raw" / "xpose" / "expose")
    again = xr.synth_expose_release(tmp_path / "a", SCALE, SEED)
    assert _digests(Path(again["folder"])) == first
    assert len(set(first.values())) == len(first)  # distinct content
    other = xr.synth_expose_release(tmp_path / "b", SCALE, SEED + 1)
    assert not set(_digests(Path(other["folder"])).values()) & set(first.values())
    # the Kinect files do not depend on the ExPose writer having run
    names, _ = nr.chosen_samples(SCALE, SEED)
    i, name = xr.front_samples(SCALE, SEED, names)[0]
    xyz = nr.release_clip(names, i, SEED).xyz
    text = nr.skeleton_text(xyz, [nr.BODY_ID + 17 * p for p in range(xyz.shape[1])])
    assert text == (ws / "raw" / "ntu" / f"{name}.skeleton").read_bytes()


def test_ntu_xpose_dag_runs_every_sample_without_quarantine(ws):
    run = mp("-C", str(ws), "run", check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert json.loads(mp("-C", str(ws), "quarantine", "list", "--json").stdout) == []
    from pipeline.workspace import Workspace

    w = Workspace.open(ws)
    samples = {p.name for p in (ws / "raw" / "xpose" / "expose").iterdir()}
    seqs = w.read_outputs("ntu_xpose_sequence")
    assert set(seqs) == samples and set(w.read_outputs("ntu_xpose_dsag")) == samples
    clips = w.read_outputs("ntu_clip")
    names, _ = nr.chosen_samples(SCALE, SEED)
    right = total = 0
    for index, name in xr.front_samples(SCALE, SEED, names):
        meta = seqs[name]["meta"]
        P = 2 if int(name[-3:]) in nr.MUTUAL else 1
        assert meta["persons"] == P and meta["pairing"]["method"] == "position"
        # the persons were put in Kinect actor order: compare with the detections by body
        det = xr.sample_detections(nr.release_clip(names, index, SEED),
                                   np.random.default_rng([SEED, index, xr._EXPOSE_SEED_TAG]))
        xyz = nr.release_clip(names, index, SEED).xyz  # (T, P, 25, 3) in body order
        actors = clips[name]["joints"]  # (P, T, 25, 3) in the reader's actor order
        body_of = [int(np.argmin([np.abs(actors[a] - xyz[:, b]).max() for b in range(P)])) for a in range(P)]
        n = meta["frames"]
        for a, b in enumerate(body_of):
            ok = np.abs(seqs[name]["rotations"][:n, a, 1:22] - det["body_pose"][:n, b]).max(axis=(1, 2, 3)) < 1e-5
            right += int(ok.sum())
            total += n
            if P == 1:
                assert ok.all(), name
    assert right / total > 0.97  # two-person frames where both SpineBase pixels nearly coincide may swap
