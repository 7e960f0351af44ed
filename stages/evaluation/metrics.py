"""Feature-space metrics: FID, diversity, multimodality, accuracy, R-precision, matching score, MPJPE.

All inputs are converted to float64. Random draws use a caller-supplied ``np.random.Generator``, so a
value is reproducible from its seed; the index streams differ from the references' global
``np.random`` (legacy RandomState) streams, the statistic computed from them is the same. Definitions
and citations: ``docs/evaluation.md`` ("Metric definitions").
"""

from __future__ import annotations

import warnings

import numpy as np

# TF-FID / T2M-GPT `calculate_frechet_distance` raises when the diagonal of sqrtm(C1 C2) has an
# imaginary part above this absolute tolerance (np.allclose(..., 0, atol=1e-3)).
IMAG_ATOL = 1e-3


def _features(x, name: str = "features", ndim: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-d array, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


# -- FID -------------------------------------------------------------------------------------------
def gaussian_stats(features) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (``np.cov(rowvar=False)``, ddof 1) of an (N, D) feature set."""
    feats = _features(features)
    if feats.shape[0] < 2:
        raise ValueError(f"features: need at least 2 rows for a covariance, got {feats.shape[0]}")
    return feats.mean(axis=0), np.atleast_2d(np.cov(feats, rowvar=False))


def frechet_distance_info(mu1, cov1, mu2, cov2, eps: float = 1e-6,
                          imag_atol: float = IMAG_ATOL) -> tuple[float, dict]:
    """Fréchet distance between N(mu1, cov1) and N(mu2, cov2), with what the computation needed.

    ``‖mu1−mu2‖² + tr(C1) + tr(C2) − 2 tr(sqrtm(C1 C2))``. If sqrtm is not finite, ``eps·I`` is added
    to both covariances (TF-FID fallback). A complex result is accepted (real part kept) when every
    diagonal imaginary part is within ``imag_atol``; otherwise ValueError.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    c1, c2 = np.atleast_2d(np.asarray(cov1, np.float64)), np.atleast_2d(np.asarray(cov2, np.float64))
    if mu1.shape != mu2.shape or c1.shape != c2.shape or c1.shape != (mu1.size, mu1.size):
        raise ValueError(f"frechet_distance: shape mismatch mu {mu1.shape}/{mu2.shape}, "
                         f"cov {c1.shape}/{c2.shape}")
    import scipy.linalg  # here, not at module level: keeps CLI start-up fast

    info = {"eps_fallback": False, "max_imag": 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        covmean = scipy.linalg.sqrtm(c1 @ c2)
        if not np.isfinite(covmean).all():
            info["eps_fallback"] = True
            offset = np.eye(c1.shape[0]) * eps
            covmean = scipy.linalg.sqrtm((c1 + offset) @ (c2 + offset))
    if not np.isfinite(covmean).all():
        raise ValueError("frechet_distance: sqrtm(C1 C2) is not finite even with the eps fallback")
    if np.iscomplexobj(covmean):
        info["max_imag"] = float(np.max(np.abs(covmean.imag)))
        diag_imag = float(np.max(np.abs(np.diagonal(covmean).imag)))
        if diag_imag > imag_atol:
            raise ValueError(f"frechet_distance: imaginary component {diag_imag:.3g} on the diagonal "
                             f"of sqrtm(C1 C2) exceeds {imag_atol:g}")
        covmean = covmean.real
    diff = mu1 - mu2
    value = float(diff @ diff + np.trace(c1) + np.trace(c2) - 2.0 * np.trace(covmean))
    return value, info


def frechet_distance(mu1, cov1, mu2, cov2, eps: float = 1e-6) -> float:
    """Fréchet distance between two Gaussians (see :func:`frechet_distance_info`)."""
    return frechet_distance_info(mu1, cov1, mu2, cov2, eps=eps)[0]


def fid(real_features, generated_features) -> float:
    """FID between Gaussian fits of real and generated (N, D) features."""
    mu1, c1 = gaussian_stats(real_features)
    mu2, c2 = gaussian_stats(generated_features)
    return frechet_distance(mu1, c1, mu2, c2)


# -- diversity / multimodality ---------------------------------------------------------------------
def diversity(features, pairs: int, rng: np.random.Generator) -> float:
    """Action2Motion/ACTOR diversity: mean distance of ``pairs`` random index pairs.

    Two independent draws of ``pairs`` indices with replacement over all N motions
    (``rng.integers(0, N, pairs)`` twice); i == j is allowed and contributes 0. ACTOR uses 200 pairs.
    """
    feats = _features(features)
    n = feats.shape[0]
    if n < 1 or pairs < 1:
        raise ValueError(f"diversity: need N >= 1 motions and pairs >= 1 (N={n}, pairs={pairs})")
    first = rng.integers(0, n, pairs)
    second = rng.integers(0, n, pairs)
    return float(np.linalg.norm(feats[first] - feats[second], axis=1).mean())


def diversity_t2m(features, times: int = 300, rng: np.random.Generator | None = None) -> float:
    """T2M-GPT diversity: two index sets of size ``times`` drawn without replacement; mean distance.

    Each set is ``choice(N, times, replace=False)`` (distinct within a set); the two sets are drawn
    independently, so position k may pair a motion with itself. Requires N > times (the reference
    asserts it; its callers pass 300 when N > 300, else 100).
    """
    feats = _features(features)
    n = feats.shape[0]
    if not n > times >= 1:
        raise ValueError(f"diversity_t2m: need N > times >= 1 (N={n}, times={times})")
    if rng is None:
        raise ValueError("diversity_t2m: pass a seeded np.random.Generator")
    first = rng.choice(n, times, replace=False)
    second = rng.choice(n, times, replace=False)
    return float(np.linalg.norm(feats[first] - feats[second], axis=1).mean())


def multimodality(features, labels, per_class: int, rng: np.random.Generator,
                  num_classes: int | None = None) -> float:
    """ACTOR multimodality: ``per_class`` same-class pairs per class; mean distance over all pairs.

    Quota loop as in ACTOR: draw a first index uniformly over all motions, skip it if its class has
    no quota left, then draw the second index uniformly over all motions until its label matches
    (rejection sampling). A motion may be paired with itself (distance 0). Classes are
    ``range(num_classes)`` when given (each must occur), else the sorted distinct labels.
    """
    feats = _features(features)
    lab = np.asarray(labels)
    if lab.shape != (feats.shape[0],):
        raise ValueError(f"multimodality: labels shape {lab.shape} does not match {feats.shape[0]} rows")
    classes = np.arange(num_classes) if num_classes is not None else np.unique(lab)
    present = set(np.unique(lab).tolist())
    missing = [c for c in classes.tolist() if c not in present]
    if missing:
        raise ValueError(f"multimodality: classes {missing} have no motions (the quota loop would "
                         f"never end)")
    index = {c: k for k, c in enumerate(classes.tolist())}
    quotas = np.full(len(classes), per_class, dtype=np.int64)
    n = feats.shape[0]
    total = 0.0
    while np.any(quotas > 0):
        first = int(rng.integers(0, n))
        k = index.get(lab[first].item())
        if k is None or quotas[k] == 0:
            continue
        second = int(rng.integers(0, n))
        while lab[second] != lab[first]:
            second = int(rng.integers(0, n))
        quotas[k] -= 1
        total += float(np.linalg.norm(feats[first] - feats[second]))
    return total / (per_class * len(classes))


def multimodality_t2m(features_per_text, pairs: int = 10,
                      rng: np.random.Generator | None = None) -> float:
    """T2M-GPT multimodality over (N, R, D) features (R generations per text, R = 30 in T2M-GPT).

    Two index sets of size ``pairs`` drawn without replacement from ``range(R)``, shared by every
    text; mean distance over the N·pairs pairs. Requires R > pairs (as the reference asserts).
    """
    feats = _features(features_per_text, "features_per_text", ndim=3)
    r = feats.shape[1]
    if not r > pairs >= 1:
        raise ValueError(f"multimodality_t2m: need R > pairs >= 1 (R={r}, pairs={pairs})")
    if rng is None:
        raise ValueError("multimodality_t2m: pass a seeded np.random.Generator")
    first = rng.choice(r, pairs, replace=False)
    second = rng.choice(r, pairs, replace=False)
    return float(np.linalg.norm(feats[:, first] - feats[:, second], axis=2).mean())


# -- accuracy --------------------------------------------------------------------------------------
def accuracy(logits_or_pred, labels, num_classes: int) -> tuple[float, np.ndarray]:
    """Classification accuracy and confusion matrix ``confusion[true, predicted]`` (int64).

    ``logits_or_pred`` is (N, C) scores (argmax taken) or (N,) predicted ids. Accuracy is
    trace / total over the N motions actually scored, not a requested count (Action2Motion#4).
    """
    scores = np.asarray(logits_or_pred)
    pred = scores.argmax(axis=1) if scores.ndim == 2 else scores.astype(np.int64)
    true = np.asarray(labels).astype(np.int64)
    if pred.shape != true.shape or true.ndim != 1 or true.size == 0:
        raise ValueError(f"accuracy: predictions {pred.shape} and labels {true.shape} must be the "
                         f"same non-empty 1-d shape")
    if true.min() < 0 or max(true.max(), pred.max()) >= num_classes:
        raise ValueError(f"accuracy: class ids must lie in [0, {num_classes})")
    confusion = np.zeros((num_classes, num_classes), dtype=np.int64)
    np.add.at(confusion, (true, pred), 1)
    return float(np.trace(confusion) / true.size), confusion


# -- text-motion retrieval -------------------------------------------------------------------------
def euclidean_distance_matrix(a, b) -> np.ndarray:
    """(N1, N2) Euclidean distances between rows of a (N1, D) and b (N2, D), float64."""
    a, b = _features(a, "a"), _features(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"euclidean_distance_matrix: dims differ ({a.shape[1]} vs {b.shape[1]})")
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(d2, 0.0))


def _batches(n: int, batch: int, drop_last: bool) -> list[slice]:
    stops = list(range(batch, n + 1, batch))
    out = [slice(s - batch, s) for s in stops]
    if not drop_last and n % batch:
        out.append(slice(n - n % batch, n))
    if not out:
        raise ValueError(f"need at least one full batch of {batch} pairs, got {n}")
    return out


def _aligned(text_emb, motion_emb, rng) -> tuple[np.ndarray, np.ndarray]:
    t, m = _features(text_emb, "text_emb"), _features(motion_emb, "motion_emb")
    if t.shape != m.shape:
        raise ValueError(f"text and motion embeddings must be aligned pairs: {t.shape} vs {m.shape}")
    if rng is not None:  # T2M/T2M-GPT's test loader shuffles the pairs before batching
        order = rng.permutation(t.shape[0])
        t, m = t[order], m[order]
    return t, m


def r_precision(text_emb, motion_emb, batch: int = 32, top_k: int = 3, drop_last: bool = True,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """R-precision top-1..top_k: within each batch of ``batch`` consecutive aligned pairs, the rank of
    the matching motion among the batch's motions by Euclidean distance to the text; hit rates are
    averaged over all pairs scored. Ties go to the lower index (stable sort).

    ``drop_last=True`` (T2M/T2M-GPT: their test loader drops the last partial batch) ignores the
    trailing N mod batch pairs; False scores them as a smaller (easier) batch. With ``rng`` the
    pairs are permuted first (``rng.permutation(N)``), like the references' shuffling loader.
    """
    t, m = _aligned(text_emb, motion_emb, rng)
    hits = np.zeros(top_k, dtype=np.float64)
    count = 0
    for sl in _batches(t.shape[0], batch, drop_last):
        dist = euclidean_distance_matrix(t[sl], m[sl])
        order = np.argsort(dist, axis=1, kind="stable")
        rank = np.argmax(order == np.arange(order.shape[0])[:, None], axis=1)
        hits += (rank[:, None] < np.arange(1, top_k + 1)[None, :]).sum(axis=0)
        count += order.shape[0]
    return hits / count


def matching_score(text_emb, motion_emb, batch: int = 32, drop_last: bool = True,
                   rng: np.random.Generator | None = None) -> float:
    """Mean distance of the matching pairs over the batches :func:`r_precision` scores (same
    ``rng`` state -> same permutation, same dropped pairs)."""
    t, m = _aligned(text_emb, motion_emb, rng)
    sls = _batches(t.shape[0], batch, drop_last)
    dists = np.concatenate([np.linalg.norm(t[sl] - m[sl], axis=1) for sl in sls])
    return float(dists.mean())


# -- joint error -----------------------------------------------------------------------------------
def mpjpe(pred_joints, true_joints, scale_to_mm: float = 1000.0, root_aligned: bool = False,
          root: int = 0) -> float:
    """Mean per-joint position error over (..., J, 3) joints, times ``scale_to_mm`` (metres -> mm).

    ``root_aligned`` subtracts joint ``root`` from each pose (per frame) before comparing.
    """
    p, t = np.asarray(pred_joints, np.float64), np.asarray(true_joints, np.float64)
    if p.shape != t.shape or p.ndim < 2 or p.shape[-1] != 3:
        raise ValueError(f"mpjpe: shapes must match and end in (J, 3): {p.shape} vs {t.shape}")
    if root_aligned:
        p = p - p[..., root:root + 1, :]
        t = t - t[..., root:root + 1, :]
    return float(np.linalg.norm(p - t, axis=-1).mean() * scale_to_mm)
