"""Synthetic NTU-Xpose / HumanAct12-Xpose data (stages/synth/xpose_dataset.py) against its truth."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stages.geometry.rotations import matrix_to_axis_angle
from stages.readers import expose as ex
from stages.readers.ntu import parse_ntu_name, read_ntu
from stages.synth.expose_writer import COLOR_CAMERA, VIDEO_SCALE
from stages.synth.xpose_dataset import synth_xpose

REPO = Path(__file__).resolve().parent.parent
N_CLIPS = 10


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("xpose")
    summary = synth_xpose(root, N_CLIPS, seed=5, quirks=True)
    with np.load(summary["truth"]) as t:
        truth = {k: t[k] for k in t.files}
    meta = json.loads(str(truth["meta"]))
    h5 = ex.read_expose_h5(root / "expose_h5" / "chunk_000.h5", rel="expose_h5/chunk_000.h5")
    return root, summary, truth, meta, h5


def _read(root: Path, sample: str, folder: str = "expose") -> ex.ExposeSample:
    return ex.read_sample_folder(root / folder / sample, root)


def _geodesic(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.linalg.norm(matrix_to_axis_angle((np.swapaxes(A, -1, -2) @ B).astype(np.float64)), axis=-1)


def _by_slot(truth: dict, sample: str, got: ex.ExposeSample, key: str, slot: int):
    """(truth values of the true person in ``slot``, the reader's values) on the frames read."""
    rows = np.isin(truth[f"{sample}.frame_ids"], got.frame_ids)
    order = truth[f"{sample}.order"][rows, slot]
    have = order >= 0
    return truth[f"{sample}.{key}"][rows][np.flatnonzero(have), order[have]], have


def test_layout_and_names(data):
    root, summary, truth, meta, _ = data
    q = summary["quirks"]
    assert set(q) == set(("gap", "nan_pose", "one_person", "extra_detection", "missing_kinect"))
    samples = summary["samples"]
    assert len(samples) == N_CLIPS == len(set(samples))
    names = [parse_ntu_name(s) for s in samples]
    assert {n.two_person for n in names} == {True, False}
    assert {(n.camera, n.replication) in {(3, 1), (2, 2)} for n in names} == {True, False}
    skeletons = sorted(p.name for p in (root / "ntu").iterdir())
    assert skeletons == sorted(f"{s}.skeleton" for s in samples if s != q["missing_kinect"])
    assert sorted(p.name for p in (root / "rgb").iterdir()) == sorted(f"{s}_rgb.avi" for s in samples)
    assert sorted(p.name for p in (root / "expose").iterdir()) == sorted(samples)
    assert [os.path.basename(p) for p in summary["h5_files"]] == ["chunk_000.h5", "chunk_001.h5"]
    assert truth["hand_axes"].shape == (30, 3)
    for clip in meta["plan"]:
        assert 40 <= clip["frames"] <= 80


def test_reader_recovers_the_known_motion(data):
    root, summary, truth, meta, _ = data
    checked = 0
    for sample in summary["samples"] + summary["humanact12_clips"]:
        if sample == summary["quirks"]["nan_pose"]:
            continue
        got = _read(root, sample, "expose" if sample.startswith("S") else "expose_humanact12")
        expected = truth[f"{sample}.frame_ids"][(truth[f"{sample}.order"] >= 0).any(axis=1)]
        np.testing.assert_array_equal(got.frame_ids, expected)
        for slot in range(2):
            rot, have = _by_slot(truth, sample, got, "rotations", slot)
            np.testing.assert_array_equal(got.present[:, slot], have)
            if not have.any():
                continue
            err = _geodesic(rot, got.rotations[have, slot])
            # noise: axis-angle sigma 0.05 (global, body) -> mean angle ~0.08; hands 0.08 + axis noise
            assert 0.04 < err[:, :22].mean() < 0.12 and err[:, :22].max() < 0.35
            assert 0.08 < err[:, 22:].mean() < 0.2 and err[:, 22:].max() < 0.6
            pelvis, _ = _by_slot(truth, sample, got, "pelvis_cam", slot)
            assert np.abs(got.joints_cam[have, slot] - pelvis).max() < 0.06
            center, _ = _by_slot(truth, sample, got, "center_px", slot)
            assert np.abs(got.center_px[have, slot] - center).max() < 12
            person = truth[f"{sample}.order"][np.isin(truth[f"{sample}.frame_ids"], got.frame_ids), slot][have]
            assert np.abs(got.betas[have, slot] - truth[f"{sample}.betas"][person]).max() < 0.3
            checked += 1
    assert checked >= N_CLIPS


def test_person_swaps_are_in_the_data_and_recorded(data):
    root, summary, truth, meta, _ = data
    pairs = [s for s in summary["samples"] if parse_ntu_name(s).two_person and s != summary["quirks"]["one_person"]]
    swaps = 0
    for sample in pairs:
        got = _read(root, sample)
        rows = np.isin(truth[f"{sample}.frame_ids"], got.frame_ids)
        order, swapped = truth[f"{sample}.order"][rows], truth[f"{sample}.swapped"][rows]
        np.testing.assert_array_equal(order[swapped], np.tile([1, 0], (swapped.sum(), 1)))
        np.testing.assert_array_equal(order[~swapped], np.tile([0, 1], ((~swapped).sum(), 1)))
        # matching each slot's box centre to the nearest true person recovers the recorded order
        centers = truth[f"{sample}.center_px"][rows]  # (F, 2 persons, 2)
        dist = np.linalg.norm(got.center_px[:, :, None] - centers[:, None], axis=-1)  # (F, slot, person)
        np.testing.assert_array_equal(dist.argmin(axis=-1), order)
        swaps += int(swapped.sum())
    assert swaps >= 2 and len(pairs) >= 2


def test_hand_truth_is_single_axis(data):
    root, summary, truth, meta, _ = data
    axes = truth["hand_axes"]
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
    signs = np.zeros((30, 2), bool)
    reads = []
    for sample in summary["samples"]:
        aa = matrix_to_axis_angle(truth[f"{sample}.rotations"][:, :, 22:].astype(np.float64))  # (E, P, 30, 3)
        angles = truth[f"{sample}.hand_angles"]
        signed = np.einsum("epjk,jk->epj", aa, axes)
        # the clean rotation is exactly about the recorded axis, by the recorded angle
        np.testing.assert_allclose(aa, signed[..., None] * axes, atol=2e-3)
        np.testing.assert_allclose(signed, angles, atol=2e-3)
        signs |= np.stack([(angles > 0).any(axis=(0, 1)), (angles < 0).any(axis=(0, 1))], axis=1)
        if sample != summary["quirks"]["nan_pose"]:
            got = _read(root, sample)
            reads.append(matrix_to_axis_angle(got.rotations[got.present][:, 22:].astype(np.float64)))
    assert signs.all()  # every joint turns both ways
    # the noisy data: each joint's principal rotation axis is the recorded one (within 10 degrees)
    v = np.concatenate(reads)  # (N, 30, 3)
    for j in range(30):
        w, vec = np.linalg.eigh(v[:, j].T @ v[:, j])
        assert abs(vec[:, -1] @ axes[j]) > np.cos(np.deg2rad(10))


def test_expose_frame_agrees_with_kinect(data):
    root, summary, truth, meta, _ = data
    assert np.array_equal(np.array(meta["kinect_to_expose"]), ex.KINECT_TO_EXPOSE)
    sample = next(s for s in summary["front_samples"]
                  if not parse_ntu_name(s).two_person and s != summary["quirks"]["missing_kinect"]
                  and s != summary["quirks"]["nan_pose"])
    got = _read(root, sample)
    kinect = read_ntu(root / "ntu" / f"{sample}.skeleton", root)
    spine_base = kinect.joints[0][got.frame_ids, 0].astype(np.float64)  # (F, 3) Kinect camera space
    np.testing.assert_allclose(got.joints_cam[:, 0], spine_base @ ex.KINECT_TO_EXPOSE.T, atol=0.06)
    np.testing.assert_allclose(kinect.channels["color_xy"][0], COLOR_CAMERA.project_kinect(kinect.joints[0]), atol=1e-3)
    # ExPose's box centre (its own camera frame) lands on the Kinect's colour pixel of SpineBase
    np.testing.assert_allclose(got.center_px[:, 0], kinect.channels["color_xy"][0][got.frame_ids, 0], atol=12)
    # a person facing the sensor: the body's forward axis (+z in SMPL-X) points at the camera (-z),
    # its up axis (+y) is image-up (-y in the ExPose frame)
    clean = truth[f"{sample}.rotations"][:, 0, 0].astype(np.float64)
    assert (clean @ [0, 0, 1.0])[:, 2].max() < -0.9 and (clean @ [0, 1.0, 0])[:, 1].max() < -0.9
    assert _geodesic(np.diag([1.0, -1.0, -1.0]), got.rotations[:, 0, 0]).mean() < 0.5


def test_quirks(data):
    root, summary, truth, meta, h5 = data
    q, detail = summary["quirks"], summary["quirk_detail"]
    gap = _read(root, q["gap"])
    assert ex.frame_gaps(gap, summary["stride"]) == [(detail["gap"]["missing"][0], detail["gap"]["missing"][1])]
    with pytest.raises(ex.ExposeValueError, match=f"{q['nan_pose']}_{detail['nan_pose']['frame']:05d}.*'body_pose' "
                                                 f"joint 4 is not finite"):
        _read(root, q["nan_pose"])
    with pytest.raises(ex.ExposeValueError, match="chunk_001.h5: row .* dsag52 joint 5 is NaN"):
        ex.read_expose_h5(root / "expose_h5" / "chunk_001.h5")
    assert q["nan_pose"] not in h5
    one = _read(root, q["one_person"])
    assert parse_ntu_name(q["one_person"]).two_person and one.present[:, 0].all() and not one.present[:, 1].any()
    extra = _read(root, q["extra_detection"])
    assert len(extra.notes) == len(detail["extra_detection"]["frames"])
    assert all("3 detections, kept the first 2" in n for n in extra.notes)
    assert len(extra.source_files) == extra.present.sum() + len(extra.notes)
    assert not (root / "ntu" / f"{q['missing_kinect']}.skeleton").exists()
    assert _read(root, q["missing_kinect"]).frames > 0


def test_h5_and_npz_layouts_agree(data):
    root, summary, truth, meta, h5 = data
    assert sorted(h5) == sorted(s for s in summary["samples"] if s != summary["quirks"]["nan_pose"])
    for sample, h in h5.items():
        n = _read(root, sample)
        np.testing.assert_array_equal(h.frame_ids, n.frame_ids)
        np.testing.assert_array_equal(h.present, n.present)
        np.testing.assert_array_equal(h.rotations, n.rotations)
        np.testing.assert_array_equal(h.betas, n.betas)
        assert (h.layout, n.layout) == ("h5", "npz") and np.isnan(h.center_px).all()


def test_video_shows_the_persons(data):
    import cv2

    root, summary, truth, meta, _ = data
    sample = next(s for s in summary["samples"] if parse_ntu_name(s).two_person)
    cap = cv2.VideoCapture(str(root / "rgb" / f"{sample}_rgb.avi"))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    kinect = truth[f"{sample}.kinect_xyz"]  # (T, P, 25, 3)
    assert len(frames) == kinect.shape[0] and frames[0].shape == (270, 480, 3) and VIDEO_SCALE == 0.25
    for f in (0, len(frames) // 2, len(frames) - 1):
        for p, channel in ((0, 2), (1, 1)):  # person 0 red, person 1 green (BGR)
            u, v = np.round(COLOR_CAMERA.project_kinect(kinect[f, p, 0]) * VIDEO_SCALE).astype(int)
            pixel = frames[f][v, u].astype(int)
            assert pixel[channel] > 200 and pixel.sum() - pixel[channel] < 60, (f, p, pixel)
    assert frames[0][0:10, 0:10].max() < 20  # background stays black


def test_humanact12_inputs(data):
    from stages.readers.humanact12 import read_raw_file

    root, summary, truth, meta, _ = data
    clips = summary["humanact12_clips"]
    assert len(clips) == max(1, N_CLIPS // 3)
    for clip in clips:
        rec = read_raw_file(root / "humanact12" / f"{clip}.npy", rel=f"{clip}.npy")
        got = _read(root, clip, "expose_humanact12")
        np.testing.assert_array_equal(got.frame_ids, np.arange(0, rec.frames, summary["stride"]))
        assert got.present[:, 0].all() and not got.present[:, 1].any()


def test_deterministic_bytes(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    synth_xpose(a, 3, seed=9, quirks=True, humanact12_clips=1)
    synth_xpose(b, 3, seed=9, quirks=True, humanact12_clips=1)
    synth_xpose(c, 3, seed=10, quirks=True, humanact12_clips=1)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert {p.suffix for p in files} >= {".skeleton", ".npz", ".h5", ".avi", ".npy"}
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert (a / "truth" / "xpose_truth.npz").read_bytes() != (c / "truth" / "xpose_truth.npz").read_bytes()


def test_modules_import_light():
    code = ("import sys, stages.readers.expose, stages.synth.expose_writer, stages.synth.xpose_dataset; "
            "print(sorted(m for m in ('torch', 'h5py', 'cv2', 'scipy', 'kornia', 'jax') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.strip() == "[]"
