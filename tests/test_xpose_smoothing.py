"""DSAG temporal smoothing (stages.xpose.smoothing): released vs the oracle, paper == closed, masks."""

from __future__ import annotations

import numpy as np
import pytest

from stages.xpose import smoothing as sm
from conftest import SHARED

ORACLE = SHARED / "oracle" / "dsag"


def noisy_rotations(n: int, t: int, seed: int = 0, sigma: float = 0.1) -> np.ndarray:
    """(n, t, 52, 3, 3) float32 rotations: a slow drift plus per-frame jitter."""
    from stages.xpose.fingers import rodrigues

    rng = np.random.default_rng(seed)
    v = np.cumsum(rng.normal(0, 0.03, (n, t, 52, 3)), axis=1) + rng.normal(0, sigma, (n, t, 52, 3))
    angle = np.linalg.norm(v, axis=-1)
    return rodrigues(v / angle[..., None], angle).astype(np.float32)


def mixed_masks(n: int, t: int) -> np.ndarray:
    """Full, trailing padding, several runs, isolated frames, empty."""
    valid = np.ones((n, t), dtype=bool)
    valid[1, t // 2:] = False
    valid[2, 3:6] = False
    valid[2, t - 4] = False
    valid[3, ::3] = False
    valid[4] = False
    valid[5, :] = np.arange(t) % 5 != 0
    return valid


@pytest.fixture(scope="module")
def oracle():
    if not ORACLE.exists():
        pytest.skip("no /work/shared oracle")
    return {k: np.load(ORACLE / f"{k}.npy") for k in ("input_rotmats", "smoothed_rotmats")}


def test_released_matches_oracle(oracle):
    res = sm.smooth(oracle["input_rotmats"], mode="released")
    assert res.rotmats.dtype == np.float32
    assert np.abs(res.rotmats - oracle["smoothed_rotmats"]).max() < 1e-6
    assert res.meta["steps"] == [{"body": 0.2, "hand": 0.02}]
    assert res.meta["orthonormalised"] is False


def test_closed_reproduces_oracle_with_batch_of_100(oracle):
    """The release is the masked operator with N = 100 and all frames valid, in float32."""
    out = sm.smooth_closed(oracle["input_rotmats"])
    assert np.abs(out - oracle["smoothed_rotmats"]).max() < 1e-6


@pytest.mark.parametrize("orthonormalise", [False, True])
def test_paper_equals_closed_with_masks(orthonormalise):
    R = noisy_rotations(6, 24, seed=1)
    valid = mixed_masks(6, 24)
    paper = sm.smooth(R, valid, mode="paper", orthonormalise=orthonormalise).rotmats
    closed = sm.smooth(R, valid, mode="closed", orthonormalise=orthonormalise).rotmats
    assert np.abs(paper - closed).max() < 1e-6
    raw_p, raw_c = sm.smooth_paper(R, valid), sm.smooth_closed(R, valid)
    assert np.abs(raw_p - raw_c).max() < 1e-10
    assert np.abs(raw_c - R).max() > 0.01          # it did smooth


def test_stencil_path_for_long_clips_equals_paper():
    T = sm.DENSE_MAX_FRAMES + 44
    R = noisy_rotations(2, T, seed=2)
    valid = np.ones((2, T), dtype=bool)
    valid[1, 100:110] = False
    valid[1, T - 30:] = False
    assert np.abs(sm.smooth_paper(R, valid) - sm.smooth_closed(R, valid)).max() < 1e-10


def test_runs_are_smoothed_independently():
    """A run's result depends only on its own frames: no coupling across a gap."""
    R = noisy_rotations(1, 30, seed=3)
    valid = np.ones((1, 30), dtype=bool)
    valid[0, 12] = False
    both = sm.smooth_closed(R, valid)
    alone = sm.smooth_closed(R[:, :12], None)
    assert np.abs(both[:, :12] - alone).max() < 1e-12


@pytest.mark.parametrize("mode", ["paper", "closed", "fidelity"])
@pytest.mark.parametrize("clips", [1, 7, 37, 100, 101])
def test_no_divergence_for_any_clip_count(mode, clips):
    R = noisy_rotations(clips, 10, seed=clips, sigma=0.3)
    raw = sm.smooth(R, mode=mode, orthonormalise=False).rotmats.astype(np.float64)
    assert np.isfinite(raw).all()
    lo, hi = R.min(axis=1, keepdims=True), R.max(axis=1, keepdims=True)   # convex combinations in time
    assert (raw >= lo - 1e-6).all() and (raw <= hi + 1e-6).all()
    ortho = sm.smooth(R, mode=mode).rotmats
    assert np.isfinite(ortho).all() and np.abs(ortho).max() <= 1 + 1e-6


def test_released_refuses_where_the_release_diverges():
    R = noisy_rotations(37, 8, seed=4)
    with pytest.raises(ValueError, match=r"diverges.*37.*2\*10\*1/37"):
        sm.smooth(R, mode="released")
    R137 = noisy_rotations(137, 8, seed=5)
    with pytest.raises(ValueError, match="batch of 37 sequences starting at sequence 100"):
        sm.smooth(R137, mode="released", batch_size=100)
    with pytest.raises(ValueError, match="empty batch"):
        sm.smooth(np.zeros((0, 8, 52, 3, 3), np.float32), mode="released")
    ok = sm.smooth(noisy_rotations(40, 8, seed=6), mode="released")   # 2*10/40 = 0.5: still stable
    assert np.isfinite(ok.rotmats).all()


def test_unstable_step_is_refused_in_masked_modes():
    with pytest.raises(ValueError, match="diverge"):
        sm.smooth(noisy_rotations(2, 8), mode="closed", lr=30.0)


@pytest.mark.parametrize("mode", ["paper", "closed", "fidelity"])
def test_no_padding_bleed(mode):
    R = noisy_rotations(6, 20, seed=7)
    valid = mixed_masks(6, 20)
    other = R.copy()
    other[~valid] = np.float32(1e3)
    other[1, -1] = np.nan
    a = sm.smooth(R, valid, mode=mode).rotmats
    b = sm.smooth(other, valid, mode=mode).rotmats
    assert np.array_equal(a[valid], b[valid])
    assert np.array_equal(b[~valid], other[~valid], equal_nan=True)       # padded frames unchanged


def test_orthonormal_after_projection_and_nearest_rotation_equals_svd():
    from stages.geometry.rotations import orthonormalise

    out = sm.smooth(noisy_rotations(3, 20, seed=8, sigma=0.3), mode="closed").rotmats.astype(np.float64)
    gram = np.swapaxes(out, -1, -2) @ out
    assert np.abs(gram - np.eye(3)).max() < 1e-6
    assert np.abs(np.linalg.det(out) - 1).max() < 1e-6
    rng = np.random.default_rng(9)
    M = np.concatenate([np.eye(3) + 0.2 * rng.normal(size=(500, 3, 3)), rng.normal(size=(500, 3, 3))])
    assert (np.linalg.det(M) < 0).any()                                   # exercises the SVD fallback
    assert np.abs(sm.nearest_rotation(M) - orthonormalise(M)).max() < 1e-10


@pytest.mark.parametrize("mode", ["paper", "closed", "fidelity", "released"])
def test_float32_out_and_deterministic(mode):
    R = noisy_rotations(40, 12, seed=10).astype(np.float64)
    a, b = sm.smooth(R, mode=mode), sm.smooth(R, mode=mode)
    assert a.rotmats.dtype == np.float32 and a.rotmats.shape == R.shape
    assert np.array_equal(a.rotmats, b.rotmats) and a.jitter == b.jitter


def test_fidelity_solves_its_linear_system():
    R = noisy_rotations(2, 15, seed=11)
    valid = np.ones((2, 15), dtype=bool)
    valid[1, 9:] = False
    x = sm.smooth_fidelity(R, valid, fidelity=2.0)
    beta = 100 * 0.2 / 2.0                                                # body joints
    mask = valid[1]
    L = sm._laplacian(mask)
    lhs = (np.eye(15) + beta * L) @ x[1, :, 0].reshape(15, 9)
    assert np.abs(lhs[mask] - R[1, mask, 0].reshape(-1, 9)).max() < 1e-10
    near = sm.smooth_fidelity(R, valid, fidelity=1e9)
    assert np.abs(near - R).max() < 1e-6
    with pytest.raises(ValueError, match="positive"):
        sm.smooth_fidelity(R, valid, fidelity=0.0)


def test_jitter_report_and_metadata():
    res = sm.smooth(noisy_rotations(5, 30, seed=12), mode="closed")
    j = res.jitter
    assert j["body_after"] < 0.05 * j["body_before"] and j["hand_after"] < j["hand_before"]
    assert res.reduction()["body"] == pytest.approx(j["body_after"] / j["body_before"])
    assert res.meta["steps"] == {"body": 0.2, "hand": 0.02} and res.meta["iterations"] == 100
    fid = sm.smooth(noisy_rotations(5, 30, seed=12), mode="fidelity")
    assert fid.meta["beta"] == {"body": 20.0, "hand": 2.0}


def test_predicted_reduction_formula():
    assert sm.predicted_jitter_reduction(0.2, 0) == pytest.approx(1.0)
    # brute force: a fine quadrature of the same integral
    w = np.linspace(0, 2 * np.pi, 200001)[:-1]
    s = np.sin(w / 2) ** 2
    for a, k in ((0.2, 100), (0.02, 100), (0.1, 7)):
        brute = np.mean(16 * s**2 * (1 - 4 * a * s) ** (2 * k)) / 6
        assert sm.predicted_jitter_reduction(a, k) == pytest.approx(brute, rel=1e-9)


def test_white_noise_reduction_matches_prediction():
    """Measured / predicted within 5%: the statistical error of ~1.9M samples with correlation
    lengths of <= ~20 frames is ~0.5% (1 sigma), and the free ends bias the estimate by
    O(kernel width / T) <= ~2.5% for T = 250 (observed: below 1%)."""
    x = np.random.default_rng(13).normal(size=(16, 250, 52, 3, 3))
    res = sm.smooth(x, mode="closed", orthonormalise=False)
    measured = res.reduction()
    for group in ("body", "hand"):
        predicted = res.jitter[f"{group}_predicted_ratio"]
        assert measured[group] == pytest.approx(predicted, rel=0.05)
    assert res.jitter["body_predicted_ratio"] < 1e-4 < res.jitter["hand_predicted_ratio"] < 1e-2


def test_paper_mode_leaves_jax_x64_off():
    import jax
    import jax.numpy as jnp

    before = jax.config.jax_enable_x64
    sm.smooth_paper(noisy_rotations(2, 6))
    assert jax.config.jax_enable_x64 == before
    if not before:
        assert jnp.zeros(1).dtype == jnp.float32


def test_input_errors():
    with pytest.raises(ValueError, match=r"\(N, T, 52, 3, 3\)"):
        sm.smooth(np.zeros((2, 5, 51, 3, 3)))
    with pytest.raises(ValueError, match="valid mask"):
        sm.smooth(np.zeros((2, 5, 52, 3, 3)), np.ones((2, 4), bool))
    R = noisy_rotations(2, 5)
    R[0, 1, 3, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        sm.smooth(R, mode="closed")
    with pytest.raises(ValueError, match="unknown smoothing mode"):
        sm.smooth(noisy_rotations(1, 3), mode="gaussian")


def test_released_one_clip_at_a_time_with_the_batch_size_equals_the_whole_batch():
    """What the pipeline's per-clip stage does: each clip's persons smoothed with the batch's N."""
    rng = np.random.default_rng(5)
    from stages.geometry.rotations import axis_angle_to_matrix

    R = axis_angle_to_matrix(rng.normal(scale=0.2, size=(50, 20, 52, 3))).astype(np.float32)
    whole = sm.smooth(R, mode="released").rotmats
    for i in (0, 17, 49):
        part = sm.smooth(R[i:i + 1], mode="released", part_of_batch=50).rotmats
        np.testing.assert_array_equal(part[0], whole[i])
    with pytest.raises(ValueError, match="diverges"):
        sm.smooth(R[:2], mode="released", part_of_batch=37)
