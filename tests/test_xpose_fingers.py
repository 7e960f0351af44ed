"""DSAG finger single-axis refinement (stages.xpose.fingers): oracle, synthetic known axes, reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stages.xpose import fingers as fg
from conftest import SHARED

ORACLE = SHARED / "oracle" / "dsag"


def expmap(v: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(v, axis=-1)
    return fg.rodrigues(v / np.maximum(angle, 1e-300)[..., None], angle)


def angle_deg(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (as lines: sign-free)."""
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(u * w, axis=-1)), 0, 1)))


def synthetic(seed: int, n: int = 12, t: int = 50, jitter: float = 0.05, negative: float = 0.45):
    """Hand joints turning about known axes (10 of 30 at azimuth +-(pi - 0.01)); angles of both signs
    (``negative`` of the range below zero); body joints random. Returns (R float32, axes, angles)."""
    rng = np.random.default_rng(seed)
    elev = rng.uniform(-1.2, 1.2, 30)
    azim = rng.uniform(-np.pi, np.pi, 30)
    azim[:10] = np.where(np.arange(10) % 2, np.pi - 0.01, -np.pi + 0.01)
    axes = np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], -1)
    phase, freq = rng.uniform(0, 2 * np.pi, (n, 1, 30)), rng.uniform(0.5, 2, (n, 1, 30))
    lo, hi = -negative * 1.6, (1 - negative) * 1.6
    angles = lo + (hi - lo) * (0.5 + 0.5 * np.sin(2 * np.pi * freq * np.linspace(0, 1, t)[None, :, None] + phase))
    R = np.empty((n, t, 52, 3, 3))
    R[:, :, :22] = expmap(rng.normal(0, 0.3, (n, t, 22, 3)))
    R[:, :, 22:] = fg.rodrigues(axes, angles) @ expmap(rng.normal(0, jitter, (n, t, 30, 3)))
    return R.astype(np.float32), axes, angles


@pytest.fixture(scope="module")
def oracle():
    if not ORACLE.exists():
        pytest.skip("no /work/shared oracle")
    names = ("smoothed_rotmats", "refined_rotmats", "median_axes", "median_elev_azim",
             "refine_angle_init", "refine_angle_final")
    data = {k: np.load(ORACLE / f"{k}.npy") for k in names}
    data["params"] = json.loads((ORACLE / "params.json").read_text())
    return data


def test_released_matches_oracle(oracle):
    S = oracle["smoothed_rotmats"]
    res = fg.refine_fingers(S, mode="released")
    assert res.meta["axis_method"] == "released" and res.meta["scope"] == "batch"
    assert np.abs(res.axes - oracle["median_axes"]).max() < 1e-6
    assert np.nanmax(np.abs(res.angles_init[:, :74] - oracle["refine_angle_init"])) < 2e-5
    assert np.nanmax(np.abs(res.angles[:, :74] - oracle["refine_angle_final"])) < 2e-5
    assert np.abs(res.rotmats - oracle["refined_rotmats"]).max() < 2e-5
    assert np.array_equal(res.rotmats[:, :, :22], S[:, :, :22])          # body untouched
    assert np.array_equal(res.rotmats[:, 74], S[:, 74])                  # the off-by-one frame
    assert np.isnan(res.angles[:, 74]).all() and res.refined[:, :74].all()


def test_released_clip_by_clip_with_the_batch_frame_count_equals_the_batch(oracle):
    """What the pipeline's per-clip stage does: the batch's axes and M, one sequence at a time."""
    S = oracle["smoothed_rotmats"]
    M = int(fg.released_valid(np.ones(S.shape[:2], bool)).sum())
    assert M == 7400
    for i in (0, 57, 99):
        one = fg.refine_fingers(S[i:i + 1], mode="released", axes=oracle["median_axes"], pooled_frames=M)
        assert np.abs(one.rotmats[0] - oracle["refined_rotmats"][i]).max() < 2e-5
    alone = fg.refine_fingers(S[:1], mode="released", axes=oracle["median_axes"])  # M = 74: far bigger steps
    assert np.abs(alone.angles[0, :74] - oracle["refine_angle_final"][0]).max() > 1e-3


def test_released_polar_medians_and_printed_losses(oracle):
    S = oracle["smoothed_rotmats"]
    v = fg.axis_samples(S, fg.released_valid(np.ones(S.shape[:2], bool))).rotvecs
    assert v.shape == (7400, 30, 3)
    assert np.abs(fg.released_polar_medians(v) - oracle["median_elev_azim"]).max() < 1e-6
    # the release prints the loss of its last iteration, i.e. after 99 updates
    res = fg.refine_fingers(S, mode="released", iterations=99)
    printed = np.array(oracle["params"]["run"]["finger_final_losses"])
    assert res.fit_loss == pytest.approx(printed, rel=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_robust_axis_recovers_known_axes_where_released_does_not(seed):
    R, axes, angles = synthetic(seed)
    robust = fg.median_axes(R, method="robust")
    released = fg.median_axes(R, method="released")
    assert angle_deg(robust, axes).max() < 2.0
    # sign: the total (signed) rotation about the returned axis is positive (where it is not a tie)
    total, spread = angles.sum(axis=(0, 1)), np.abs(angles).sum(axis=(0, 1))
    clear = np.abs(total) > 0.1 * spread
    assert clear.sum() > 20
    assert np.array_equal(np.sign(np.sum(robust * axes, axis=1))[clear], np.sign(total)[clear])
    assert angle_deg(released, axes).max() > 20.0                    # wrap + antipodal axes break it
    assert np.abs(np.linalg.norm(robust, axis=1) - 1).max() < 1e-12


def test_closed_angles_recover_truth():
    R, axes, angles = synthetic(2, jitter=0.003)
    res = fg.refine_fingers(R, mode="closed")
    assert np.sum(res.axes * axes, axis=1).min() > 0
    assert np.abs(res.angles - angles).max() < 0.02
    assert (angles < 0).mean() > 0.3                                  # both signs were present


def test_closed_form_is_the_minimiser():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(30, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    S = fg.rodrigues(u, rng.uniform(-3, 3, (4, 30))) + 0.1 * rng.normal(size=(4, 30, 3, 3))
    theta = fg.fit_angles_closed(S, u)
    grid = np.linspace(-np.pi, np.pi, 20001)
    losses = np.sum((fg.rodrigues(u[None, None], grid[:, None, None])[..., :2] - S[None, ..., :2]) ** 2,
                    axis=(-2, -1))                                   # (grid, 4, 30)
    best = grid[np.argmin(losses, axis=0)]
    diff = np.angle(np.exp(1j * (best - theta)))
    assert np.abs(diff).max() < 2 * (grid[1] - grid[0])


def test_paper_agrees_with_closed():
    R, axes, _ = synthetic(4, n=4, t=30)
    S = R[:, :, 22:].reshape(-1, 30, 3, 3).astype(np.float64)
    u = fg.median_axes(R)
    init = np.sum(fg.rotation_vectors(S) * u, axis=-1)
    paper = fg.fit_angles_paper(S, u, init)
    closed = fg.fit_angles_closed(S, u)
    assert np.abs(paper - closed).max() < 1e-5
    res = fg.refine_fingers(R, mode="paper")
    assert np.nanmax(np.abs(res.angles - fg.refine_fingers(R, mode="closed").angles)) < 1e-5


def test_rotation_vectors_round_trip_near_zero_and_pi():
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 100), np.full(100, 1e-9), np.pi - rng.uniform(0, 1e-6, 100),
                             rng.uniform(0, 0.01, 100)])
    R = fg.rodrigues(axes, angles)
    v = fg.rotation_vectors(R)
    assert np.abs(np.linalg.norm(v, axis=1) - angles).max() < 1e-7
    assert np.abs(expmap(v) - R).max() < 1e-7
    scaled = 1.05 * R                                                 # non-orthonormal: projected first
    assert np.abs(fg.rotation_vectors(scaled) - v).max() < 1e-9


@pytest.mark.parametrize("mode", ["closed", "paper", "released"])
def test_body_and_padded_frames_untouched(mode):
    R, _, _ = synthetic(6, n=5, t=20)
    valid = np.ones((5, 20), dtype=bool)
    valid[1, 12:] = False
    valid[3, 4:7] = False
    res = fg.refine_fingers(R, valid, mode=mode)
    assert res.rotmats.dtype == np.float32
    assert np.array_equal(res.rotmats[:, :, :22], R[:, :, :22])
    assert np.array_equal(res.rotmats[~res.refined], R[~res.refined])
    assert np.array_equal(res.refined, fg.released_valid(valid) if mode == "released" else valid)
    assert not np.array_equal(res.rotmats[res.refined], R[res.refined])
    assert np.isnan(res.angles[~res.refined]).all() and np.isfinite(res.angles[res.refined]).all()


def test_residual_report():
    R, axes, angles = synthetic(7, n=3, t=20, jitter=0.0)
    clean = fg.refine_fingers(R, mode="closed")
    assert clean.geodesic_rms_deg.shape == (30,) and clean.fit_loss.shape == (30,)
    assert clean.geodesic_rms_deg.max() < 1e-3 and clean.fit_loss.max() < 1e-12
    noisy, _, _ = synthetic(7, n=3, t=20, jitter=0.05)
    res = fg.refine_fingers(noisy, mode="closed")
    assert (res.geodesic_rms_deg > 1.0).all() and (res.geodesic_rms_deg < 10.0).all()
    # fit loss = mean over refined frames x 3 x 2 of the squared 6D difference, recomputed here
    got = res.rotmats[:, :, 22:].astype(np.float64)
    manual = np.mean((got[..., :2] - noisy[:, :, 22:, :, :2]) ** 2, axis=(0, 1, 3, 4))
    assert res.fit_loss == pytest.approx(manual, rel=1e-9)


def test_pooling_and_batch_scope():
    R, _, _ = synthetic(8, n=7, t=15)
    valid = np.ones((7, 15), dtype=bool)
    valid[2, 9:] = False
    for method in ("robust", "released"):
        whole = fg.median_axes(R, valid, method=method)
        pooled = fg.median_axes_pooled([(R[:3], valid[:3]), (R[3:4], None if valid[3].all() else valid[3:4]),
                                        (R[4:], valid[4:])], method=method)
        assert np.array_equal(whole, pooled)
    pool = fg.pool_samples([fg.axis_samples(R[:2]), fg.axis_samples(R[2:])])
    assert pool.frames == 7 * 15 and pool.rotvecs.dtype == np.float32
    per_batch = fg.batch_median_axes(R, valid, method="robust", batch_size=3)
    assert per_batch.shape == (3, 30, 3)
    assert np.array_equal(per_batch[1], fg.median_axes(R[3:6], valid[3:6]))
    res = fg.refine_fingers(R, valid, scope="batch", batch_size=3)
    assert res.batch_axes.shape == (3, 30, 3) and np.array_equal(res.axes, per_batch[0])
    assert res.meta["frames_per_batch"] == [39, 45, 15]


def test_given_axes_are_used_and_checked():
    R, axes, _ = synthetic(9, n=3, t=10)
    res = fg.refine_fingers(R, axes=axes * 2.0)
    assert np.allclose(res.axes, axes) and res.meta["axis_method"] == "given"
    with pytest.raises(ValueError, match=r"\(30, 3\)"):
        fg.refine_fingers(R, axes=axes[:5])
    with pytest.raises(ValueError, match="unknown finger mode"):
        fg.refine_fingers(R, mode="gd")
    empty = np.zeros((2, 10), dtype=bool)
    with pytest.raises(ValueError, match="no valid frames"):
        fg.refine_fingers(R[:2], empty)
