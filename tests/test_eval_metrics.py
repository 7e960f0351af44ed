"""Feature-space metrics and interval summaries (stages.evaluation.metrics / intervals)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from stages.evaluation import intervals, metrics


def _psd(rng: np.random.Generator, d: int) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T + 0.1 * np.eye(d)


# -- FID -------------------------------------------------------------------------------------------
def test_frechet_isotropic_closed_form():
    # N(0, I) vs N(mu, s² I): ‖mu‖² + tr(I + s²I − 2 s I) = ‖mu‖² + d (1 − s)².
    d, s = 5, 1.7
    mu = np.arange(d, dtype=float) * 0.3
    value = metrics.frechet_distance(np.zeros(d), np.eye(d), mu, s**2 * np.eye(d))
    assert value == pytest.approx(mu @ mu + d * (1 - s) ** 2, rel=1e-12)


def test_frechet_general_matches_symmetric_form():
    # tr sqrt(C1 C2) = tr sqrt(C1^½ C2 C1^½) (similar matrices); the latter via eigh only.
    rng = np.random.default_rng(3)
    d = 6
    c1, c2 = _psd(rng, d), _psd(rng, d)
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    w, v = np.linalg.eigh(c1)
    r1 = (v * np.sqrt(w)) @ v.T
    inner = np.linalg.eigvalsh(r1 @ c2 @ r1)
    expected = np.sum((mu1 - mu2) ** 2) + np.trace(c1) + np.trace(c2) - 2 * np.sum(np.sqrt(inner))
    assert metrics.frechet_distance(mu1, c1, mu2, c2) == pytest.approx(expected, rel=1e-9)


def test_fid_large_samples_close_to_closed_form():
    rng = np.random.default_rng(0)
    d, s, n = 4, 0.5, 200_000
    mu = np.array([1.0, -0.5, 0.0, 2.0])
    real = rng.normal(size=(n, d))
    gen = mu + s * rng.normal(size=(n, d))
    assert metrics.fid(real, gen) == pytest.approx(mu @ mu + d * (1 - s) ** 2, abs=0.03)


def test_fid_of_set_with_itself_is_zero():
    feats = np.random.default_rng(1).normal(size=(500, 8))
    assert abs(metrics.fid(feats, feats)) < 1e-8


def test_frechet_eps_fallback_and_imaginary_error():
    # sqrtm of the nilpotent product I @ N is not finite -> eps·I is added to both matrices.
    nilpotent = np.array([[0.0, 1.0], [0.0, 0.0]])
    value, info = metrics.frechet_distance_info(np.zeros(2), np.eye(2), np.zeros(2), nilpotent)
    assert info["eps_fallback"] is True and math.isfinite(value)
    _, info = metrics.frechet_distance_info(np.zeros(2), np.eye(2), np.zeros(2), np.eye(2))
    assert info["eps_fallback"] is False
    # A product with a negative eigenvalue has a genuinely imaginary square root.
    with pytest.raises(ValueError, match="imaginary component"):
        metrics.frechet_distance(np.zeros(2), np.eye(2), np.zeros(2), np.diag([1.0, -1.0]))


def test_gaussian_stats_float64_and_ddof1():
    feats = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 8.0]], dtype=np.float32)
    mu, cov = metrics.gaussian_stats(feats)
    assert mu.dtype == np.float64 and cov.dtype == np.float64
    assert cov[0, 0] == pytest.approx(4.0)  # var([0,2,4], ddof=1)
    with pytest.raises(ValueError, match="at least 2"):
        metrics.gaussian_stats(feats[:1])


# -- diversity / multimodality ---------------------------------------------------------------------
def test_diversity_reproducible_and_seed_dependent():
    feats = np.random.default_rng(5).normal(size=(300, 30))
    a = metrics.diversity(feats, 200, np.random.default_rng(0))
    b = metrics.diversity(feats, 200, np.random.default_rng(0))
    c = metrics.diversity(feats, 200, np.random.default_rng(1))
    assert a == b and a != c
    t1 = metrics.diversity_t2m(feats, 100, np.random.default_rng(0))
    assert t1 == metrics.diversity_t2m(feats, 100, np.random.default_rng(0))
    assert t1 != metrics.diversity_t2m(feats, 100, np.random.default_rng(1))


def test_diversity_hand_value_and_t2m_requires_more_motions():
    feats = np.array([[0.0, 0.0], [3.0, 4.0]])  # distance 5; self-pairs give 0
    replay = np.random.default_rng(0)
    first, second = replay.integers(0, 2, 50), replay.integers(0, 2, 50)
    expected = 5.0 * np.mean(first != second)
    rng = np.random.default_rng(0)
    assert metrics.diversity(feats, 50, rng) == pytest.approx(expected)
    with pytest.raises(ValueError, match="N > times"):
        metrics.diversity_t2m(feats, 2, np.random.default_rng(0))


def test_multimodality_identical_features_per_class_is_zero():
    labels = np.repeat(np.arange(4), 10)
    feats = np.repeat(np.random.default_rng(2).normal(size=(4, 16)), 10, axis=0)
    assert metrics.multimodality(feats, labels, 20, np.random.default_rng(0)) == 0.0


def test_multimodality_reproducible_seed_dependent_and_class_checked():
    rng = np.random.default_rng(7)
    labels = rng.integers(0, 3, 90)
    feats = rng.normal(size=(90, 8))
    a = metrics.multimodality(feats, labels, 20, np.random.default_rng(0))
    assert a == metrics.multimodality(feats, labels, 20, np.random.default_rng(0))
    assert a != metrics.multimodality(feats, labels, 20, np.random.default_rng(1))
    # Same-class distances only: far-apart class centres do not enter multimodality.
    shifted = feats + 1000.0 * labels[:, None]
    assert metrics.multimodality(shifted, labels, 20, np.random.default_rng(0)) == pytest.approx(a)
    with pytest.raises(ValueError, match=r"classes \[3\]"):
        metrics.multimodality(feats, labels, 5, np.random.default_rng(0), num_classes=4)


def test_multimodality_t2m():
    rng = np.random.default_rng(0)
    same = np.repeat(rng.normal(size=(5, 1, 8)), 30, axis=1)
    assert metrics.multimodality_t2m(same, 10, np.random.default_rng(0)) == 0.0
    feats = rng.normal(size=(5, 30, 8))
    a = metrics.multimodality_t2m(feats, 10, np.random.default_rng(0))
    assert a == metrics.multimodality_t2m(feats, 10, np.random.default_rng(0))
    assert a != metrics.multimodality_t2m(feats, 10, np.random.default_rng(2))
    with pytest.raises(ValueError, match="R > pairs"):
        metrics.multimodality_t2m(feats[:, :10], 10, np.random.default_rng(0))


# -- accuracy, retrieval, MPJPE --------------------------------------------------------------------
def test_accuracy_uses_real_count():
    logits = np.array([[2.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 3.0, 0.0]])
    acc, conf = metrics.accuracy(logits, [0, 1, 2], 3)
    assert acc == pytest.approx(2 / 3)
    assert conf[2, 1] == 1 and np.trace(conf) == 2 and conf.sum() == 3
    acc2, _ = metrics.accuracy(np.array([0, 1, 1]), np.array([0, 1, 2]), 3)
    assert acc2 == acc


def test_r_precision_perfect_and_shuffled():
    emb = np.random.default_rng(0).normal(size=(70, 16)) * 10
    rp = metrics.r_precision(emb, emb)
    assert rp.shape == (3,) and np.all(rp == 1.0)
    assert metrics.matching_score(emb, emb) == pytest.approx(0.0, abs=1e-9)
    # Reversing the motions inside each batch: no text is nearest to its own motion (in general).
    motions = emb.copy()
    motions[:64] = np.concatenate([emb[31::-1], emb[63:31:-1]])
    assert metrics.r_precision(emb, motions)[0] < 0.2


def test_r_precision_drop_last_and_hand_ranks():
    # batch of 2: text 0 nearest to motion 1, text 1 nearest to motion 1 -> top1 = 1/2, top2 = 1.
    text = np.array([[0.0], [1.0], [5.0]])
    motion = np.array([[10.0], [0.5], [50.0]])
    rp = metrics.r_precision(text, motion, batch=2, top_k=2)
    assert rp.tolist() == [0.5, 1.0]
    assert metrics.matching_score(text, motion, batch=2) == pytest.approx((10.0 + 0.5) / 2)
    # drop_last=False adds the trailing 1-element batch (always a hit).
    assert metrics.r_precision(text, motion, batch=2, top_k=2, drop_last=False).tolist() == \
        pytest.approx([2 / 3, 1.0])
    with pytest.raises(ValueError, match="full batch"):
        metrics.r_precision(text, motion, batch=32)


def test_euclidean_distance_matrix():
    a = np.random.default_rng(0).normal(size=(5, 3))
    b = np.random.default_rng(1).normal(size=(4, 3))
    direct = np.linalg.norm(a[:, None] - b[None], axis=-1)
    np.testing.assert_allclose(metrics.euclidean_distance_matrix(a, b), direct, atol=1e-12)


def test_mpjpe_scale_and_root_alignment():
    true = np.zeros((2, 3, 4, 3))
    pred = true + np.array([0.0, 0.003, 0.004])  # 5 mm everywhere, same offset for all joints
    assert metrics.mpjpe(pred, true) == pytest.approx(5.0)
    assert metrics.mpjpe(pred, true, root_aligned=True) == pytest.approx(0.0)


# -- intervals -------------------------------------------------------------------------------------
def test_summarise_hand_values():
    s = intervals.summarise([1.0, 2.0, 3.0, 4.0], name="fid")
    assert s["mean"] == 2.5 and s["n"] == 4
    assert s["std"] == pytest.approx(math.sqrt(1.25))  # ddof 0
    assert s["actor_interval"] == pytest.approx(1.96 * 1.25)
    assert s["t2m_interval"] == pytest.approx(1.96 * math.sqrt(1.25) / 2)
    half = scipy.stats.t.ppf(0.975, 3) * math.sqrt(5 / 3) / 2
    assert s["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert intervals.format_summary(s, "actor", 2) == "2.50 ± 2.45"
    acc = intervals.summarise([0.9, 0.8], scale=100.0)
    assert acc["actor_interval"] == pytest.approx(1.96 * 25.0)
    assert intervals.summarise([3.0])["ci95"] is None


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=30))
def test_ci95_contains_mean_and_ordering(values):
    s = intervals.summarise(values)
    lo, hi = s["ci95"]
    assert lo <= s["mean"] + 1e-9 and s["mean"] - 1e-9 <= hi
    assert s["t2m_interval"] <= (hi - lo) / 2 + 1e-9  # t quantile and ddof 1 only widen it


def test_r_precision_shuffle_is_seeded():
    rng = np.random.default_rng(9)
    text = rng.normal(size=(100, 8))
    motion = text + rng.normal(size=(100, 8)) * 1.5
    a = metrics.r_precision(text, motion, rng=np.random.default_rng(0))
    assert np.array_equal(a, metrics.r_precision(text, motion, rng=np.random.default_rng(0)))
    assert not np.array_equal(a, metrics.r_precision(text, motion, rng=np.random.default_rng(1)))
    assert np.all(np.diff(a) >= 0)  # top-1 <= top-2 <= top-3
