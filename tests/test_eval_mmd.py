"""MMD estimators, variants and the class-conditional protocol (stages.evaluation.mmd)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from stages.evaluation import mmd as M

E = math.exp


def test_bandwidth_grid_and_kernel():
    assert M.BANDWIDTHS.shape == (14,) and M.BANDWIDTHS[0] == 1e-4 and M.BANDWIDTHS[-1] == 1e9
    k = M.gaussian_kernel([[0.0, 0.0]], [[3.0, 4.0]], 5.0)
    assert k[0, 0] == pytest.approx(E(-25.0 / 5.0))  # exp(-d²/bw), no 2σ²


def test_single_points_closed_form():
    # x = {0}, y = {d}: biased MMD² = 2 − 2 exp(−d²/bw).
    assert M.mmd2_biased([[0.0]], [[3.0]], 4.0) == pytest.approx(2 - 2 * E(-9 / 4))


def test_two_point_example_by_hand():
    # x = {0, 1}, y = {2, 3}, bw = 1. Distances²: xx 1, yy 1, xy (0,2)=4 (0,3)=9 (1,2)=1 (1,3)=4.
    x, y = np.array([[0.0], [1.0]]), np.array([[2.0], [3.0]])
    kxy_mean = (2 * E(-4) + E(-9) + E(-1)) / 4
    biased = (2 + 2 * E(-1)) / 4 * 2 - 2 * kxy_mean
    # paired U-statistic: (i,j)=(0,1): k(0,1)+k(2,3)−2k(0,3); (1,0): k(1,0)+k(3,2)−2k(1,2) = 0.
    paired = (2 * E(-1) - 2 * E(-9) + 0.0) / 2
    gretton = E(-1) + E(-1) - 2 * kxy_mean
    assert M.mmd2_biased(x, y, 1.0) == pytest.approx(biased, rel=1e-12)
    assert M.mmd2_unbiased(x, y, 1.0) == pytest.approx(paired, rel=1e-12)
    assert M.mmd2_unbiased_mn(x, y, 1.0) == pytest.approx(gretton, rel=1e-12)
    # several bandwidths at once give the per-bandwidth values
    many = M.mmd2_biased(x, y, [1.0, 2.0])
    assert many.shape == (2,) and many[0] == pytest.approx(biased)


def test_identical_sets():
    x = np.random.default_rng(0).normal(size=(20, 6))
    assert np.all(M.mmd2_biased(x, x, M.BANDWIDTHS) == 0.0)
    assert np.all(np.abs(M.mmd2_unbiased(x, x, M.BANDWIDTHS)) < 1e-12)
    assert M.mmd(x, x, M.DSAG_MUGL) == 0.0
    assert M.mmd(x, x, M.SA_GCN) < 1e-6


def test_biased_unbiased_identity():
    # With m = n and trace(H) = Σ_i (2 − 2 k(x_i, y_i)): m² B = m(m−1) U + tr H.
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(7, 3)), rng.normal(size=(7, 3)) + 0.5
    bw = 2.0
    b, u = M.mmd2_biased(x, y, bw), M.mmd2_unbiased(x, y, bw)
    tr_h = np.sum(2 - 2 * np.exp(-np.sum((x - y) ** 2, axis=1) / bw))
    assert 49 * b == pytest.approx(42 * u + tr_h, rel=1e-12)


def test_variant_aggregates_on_constructed_example():
    # Per-bandwidth values rise then fall: max = 0.5; running max = [0.1, 0.3, 0.5, 0.5].
    v = np.array([0.1, 0.3, 0.5, 0.2])
    mx = M.MMDVariant("t_max", "biased", False, "max", (1.0, 2.0, 3.0, 4.0))
    rm = M.MMDVariant("t_rm", "biased", False, "running_max_mean", (1.0, 2.0, 3.0, 4.0))
    assert M.reduce_bandwidths(v, mx) == pytest.approx(0.5)
    assert M.reduce_bandwidths(v, rm) == pytest.approx((0.1 + 0.3 + 0.5 + 0.5) / 4)
    # negative values (unbiased estimates) never push either aggregate below 0
    assert M.reduce_bandwidths([-0.2, -0.1], mx) == 0.0


def test_published_variants_relations():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(30, 4)), rng.normal(size=(30, 4)) + 0.3
    u = M.mmd2_unbiased(x, y, M.BANDWIDTHS)
    b = M.mmd2_biased(x, y, M.BANDWIDTHS)
    assert M.mmd(x, y, M.SA_GCN) == pytest.approx(math.sqrt(max(u.max(), 0.0)))
    assert M.mmd(x, y, M.DSAG_MUGL) == pytest.approx(np.maximum.accumulate(b).mean())
    # MMD² < 1 here, so taking the root makes the value larger; running-max mean <= max.
    rooted = M.MMDVariant("u_sqrt_rm", "biased", True, "running_max_mean")
    assert M.mmd(x, y, rooted) > M.mmd(x, y, M.DSAG_MUGL)
    assert M.mmd(x, y, M.DSAG_MUGL) < b.max()


def test_mmd_a_and_s_differ_and_match_definitions():
    rng = np.random.default_rng(3)
    real = rng.normal(size=(12, 5, 4, 3))
    gen = rng.normal(size=(12, 5, 4, 3)) + 0.2
    for variant in (M.SA_GCN, M.DSAG_MUGL):
        per_frame = np.stack([M._per_bandwidth(real[:, t].reshape(12, -1), gen[:, t].reshape(12, -1),
                                               variant) for t in range(5)])
        assert M.mmd_a(real, gen, variant) == pytest.approx(
            M.reduce_bandwidths(per_frame.mean(0), variant), rel=1e-12)
        assert M.mmd_s(real, gen, variant) == pytest.approx(
            M.mmd(real.reshape(12, -1), gen.reshape(12, -1), variant), rel=1e-12)
    with pytest.raises(ValueError, match="equal set sizes"):
        M.mmd(real[:5].reshape(5, -1), gen.reshape(12, -1), M.SA_GCN)


@settings(max_examples=40, deadline=None)
@given(hnp.arrays(np.float64, (5, 3), elements=st.floats(-3, 3)),
       hnp.arrays(np.float64, (5, 3), elements=st.floats(-3, 3)),
       st.sampled_from([0.1, 1.0, 10.0]))
def test_properties_symmetric_nonnegative(x, y, bw):
    for fn in (M.mmd2_biased, M.mmd2_unbiased, M.mmd2_unbiased_mn):
        assert fn(x, y, bw) == pytest.approx(fn(y, x, bw), abs=1e-12)
    assert M.mmd2_biased(x, y, bw) >= -1e-12
    assert M.mmd(x, y, M.SA_GCN) >= 0.0 and M.mmd(x, y, M.DSAG_MUGL) >= 0.0


# -- class-conditional protocol --------------------------------------------------------------------
def _toy(rng, n_per=(6, 9), t=8, offset=0.0):
    labels = np.repeat(np.arange(len(n_per)), n_per)
    joints = rng.normal(size=(labels.size, t, 4, 3)) + offset + labels[:, None, None, None]
    return joints, labels


def test_class_conditional_records_settings_and_equalises():
    rng = np.random.default_rng(4)
    real, rl = _toy(rng, (6, 9))
    gen, gl = _toy(rng, (8, 5), t=10, offset=0.1)
    out = M.class_conditional_mmd(real, rl, gen, gl, M.SA_GCN, mode="a", rng=0)
    assert out["counts"] == {"0": {"real": 6, "gen": 6}, "1": {"real": 5, "gen": 5}}
    assert out["available"]["1"] == {"real": 9, "gen": 5}
    assert out["frames"] == 8 and out["source_frames"] == {"real": 8, "gen": 10}
    assert out["variant"]["name"] == "sa_gcn" and len(out["variant"]["bandwidths"]) == 14
    assert out["mean"] == pytest.approx(np.mean(list(out["per_class"].values())))
    again = M.class_conditional_mmd(real, rl, gen, gl, M.SA_GCN, mode="a", rng=0)
    assert again == out
    other = M.class_conditional_mmd(real, rl, gen, gl, M.SA_GCN, mode="a", rng=1)
    assert other["per_class"]["1"] != out["per_class"]["1"]  # a different subsample of class 1
    # replay: class 0 keeps all 6 real and draws 6 of its 8 generated (the first draw of seed 0)
    pick = np.sort(np.random.default_rng(0).choice(8, 6, replace=False))
    manual = M.mmd_a(real[rl == 0], gen[gl == 0][pick, :8], M.SA_GCN)
    assert out["per_class"]["0"] == pytest.approx(manual, rel=1e-12)
    first = M.class_conditional_mmd(real, rl, gen, gl, M.DSAG_MUGL, mode="s", per_class=4,
                                    select="first")
    assert first["counts"]["0"] == {"real": 4, "gen": 4} and first["metric"] == "mmd_s"
    manual = M.mmd_s(real[rl == 0][:4], gen[gl == 0][:4, :8], M.DSAG_MUGL)
    assert first["per_class"]["0"] == pytest.approx(manual)


def test_class_conditional_same_data_is_zero_and_normalisation():
    rng = np.random.default_rng(5)
    real, rl = _toy(rng)
    out = M.class_conditional_mmd(real, rl, real, rl, M.DSAG_MUGL, mode="s")
    assert out["mean"] == 0.0
    # A per-sequence global translation is removed by root normalisation.
    moved = real + rng.normal(size=(real.shape[0], 1, 1, 3)) * 5
    raw = M.class_conditional_mmd(real, rl, moved, rl, M.DSAG_MUGL, mode="a")
    rooted = M.class_conditional_mmd(real, rl, moved, rl, M.DSAG_MUGL, mode="a",
                                     normalise="first_frame_root")
    assert raw["mean"] > 0.01 and rooted["mean"] == pytest.approx(0.0, abs=1e-9)
    assert rooted["normalise"] == "first_frame_root"


def test_class_conditional_frames_and_errors():
    rng = np.random.default_rng(6)
    real, rl = _toy(rng, t=9)
    resampled = M._resample(real.reshape(real.shape[0], 9, -1), 5)
    np.testing.assert_allclose(resampled, real.reshape(real.shape[0], 9, -1)[:, ::2])
    out = M.class_conditional_mmd(real, rl, real, rl, M.DSAG_MUGL, frames=5, frame_mode="resample")
    assert out["frames"] == 5 and out["frame_mode"] == "resample" and out["mean"] == 0.0
    with pytest.raises(ValueError, match="fewer than"):
        M.class_conditional_mmd(real, rl, real, rl, M.DSAG_MUGL, frames=20)
    with pytest.raises(ValueError, match=r"classes \[1, 2\]"):
        M.class_conditional_mmd(real, rl, real, np.where(rl == 1, 2, rl), M.DSAG_MUGL)
    skipped = M.class_conditional_mmd(real, rl, real, np.where(rl == 1, 2, rl), M.DSAG_MUGL,
                                      skip_missing=True)
    assert skipped["skipped_classes"] == [1, 2] and skipped["classes"] == [0]


def test_real_humanml3d_joints_ordering():
    """On a real HumanML3D clip (metres): MMD grows with the size of a perturbation, for both variants."""
    from conftest import SHARED

    path = SHARED / "samples" / "humanml3d" / "new_joints_012314.npy"
    if not path.is_file():
        pytest.skip(f"{path} is absent (../shared)")
    clip = np.load(path).astype(np.float64)  # (T, 22, 3)
    windows = np.stack([clip[s:s + 20] for s in range(0, clip.shape[0] - 20, 5)])  # (N, 20, 22, 3)
    labels = np.zeros(windows.shape[0], dtype=np.int64)
    noise = np.random.default_rng(0).normal(size=windows.shape)
    for variant in (M.SA_GCN, M.DSAG_MUGL):
        values = [M.class_conditional_mmd(windows, labels, windows + s * noise, labels, variant,
                                          mode=mode, normalise="root_relative")["mean"]
                  for mode in ("a", "s") for s in (0.0, 0.01, 0.1)]
        for a_or_s in (values[:3], values[3:]):
            assert a_or_s[0] < 1e-6 and a_or_s[0] < a_or_s[1] < a_or_s[2]
