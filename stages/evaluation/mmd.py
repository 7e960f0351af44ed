"""Maximum mean discrepancy on raw 3D joints (MMD-A per frame, MMD-S per sequence), every variant named.

Kernel ``k(a, b) = exp(−‖a − b‖² / bw)``: the bandwidth divides the squared distance (no 2σ²), as in
SA-GCN, Kinetic-GAN, MUGL and DSAG. Estimators for sets x (m) and y (n), K the kernel matrices:

* ``biased``: V-statistic mean(Kxx) + mean(Kyy) − 2 mean(Kxy) (≥ 0; = DSAG/MUGL mean(Kxx+Kyy−2Kxy)
  when m = n).
* ``unbiased``: SA-GCN paired U-statistic Σ_{i≠j} h_ij / (m(m−1)), h_ij = k(x_i,x_j) + k(y_i,y_j) −
  k(x_i,y_j) − k(x_j,y_i); needs m = n and depends on which x_i is paired with which y_i.
* ``unbiased_mn``: Gretton et al. (2012) eq. 3, any m, n ≥ 2, independent of order (not used by the
  references; offered as the textbook estimator).

A variant then optionally takes the square root (of the estimate clipped at 0) and reduces the 14
per-bandwidth values with ``max`` (SA-GCN) or ``running_max_mean`` (DSAG/MUGL); both references start
their running maximum at 0, so both aggregates are ≥ 0. See docs/evaluation.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

# 10^j, j = -4..9 (SA-GCN evaluation.py, DSAG/MUGL metrics/mmd.py): 14 bandwidths.
BANDWIDTHS = 10.0 ** np.arange(-4, 10)

ESTIMATORS = ("unbiased", "unbiased_mn", "biased")
AGGREGATES = ("max", "running_max_mean")


@dataclass(frozen=True)
class MMDVariant:
    """One fully specified MMD definition (see module docstring)."""

    name: str
    estimator: str
    sqrt: bool
    aggregate: str
    bandwidths: tuple[float, ...] = tuple(BANDWIDTHS.tolist())

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"MMDVariant {self.name!r}: estimator must be one of {ESTIMATORS}")
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"MMDVariant {self.name!r}: aggregate must be one of {AGGREGATES}")
        if not self.bandwidths or min(self.bandwidths) <= 0:
            raise ValueError(f"MMDVariant {self.name!r}: bandwidths must be a non-empty list of "
                             f"positive numbers")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["bandwidths"] = [float(b) for b in self.bandwidths]
        return d


# PingYu-iris/SA-GCN evaluation.py (also DegardinBruno/Kinetic-GAN evaluation/mmd-actions.py):
# unbiased, square root, max over bandwidths; the caller averages over classes.
SA_GCN = MMDVariant("sa_gcn", "unbiased", True, "max")
# skelemoa/dsag and skelemoa/mugl metrics/mmd.py: biased, no root, mean of the running maximum.
DSAG_MUGL = MMDVariant("dsag_mugl", "biased", False, "running_max_mean")
VARIANTS = {v.name: v for v in (SA_GCN, DSAG_MUGL)}


# -- kernels and estimators ------------------------------------------------------------------------
def _sq_dists(a: np.ndarray, b: np.ndarray, same: bool = False) -> np.ndarray:
    """Squared distances (..., m, n) between rows of a (..., m, D) and b (..., n, D), clipped at 0.

    ‖a‖² + ‖b‖² − 2 a·b (batched BLAS); for ``same`` (a is b) the diagonal is set to exactly 0.
    """
    d2 = ((a * a).sum(-1)[..., :, None] + (b * b).sum(-1)[..., None, :]
          - 2.0 * np.matmul(a, np.swapaxes(b, -1, -2)))
    d2 = np.maximum(d2, 0.0)
    if same:
        idx = np.arange(a.shape[-2])
        d2[..., idx, idx] = 0.0
    return d2


def gaussian_kernel(a, b, bandwidth: float) -> np.ndarray:
    """(m, n) matrix exp(−‖a_i − b_j‖² / bandwidth) for a (m, D) and b (n, D) (1-d: one vector)."""
    a, b = np.atleast_2d(np.asarray(a, np.float64)), np.atleast_2d(np.asarray(b, np.float64))
    return np.exp(-_sq_dists(a, b) / bandwidth)


def _mmd2_all(x: np.ndarray, y: np.ndarray, bandwidths, estimator: str) -> np.ndarray:
    """MMD² estimates (..., B) for sets x (..., m, D), y (..., n, D) and every bandwidth."""
    m, n = x.shape[-2], y.shape[-2]
    if estimator == "unbiased" and m != n:
        raise ValueError(f"unbiased (paired) MMD needs equal set sizes, got {m} and {n}")
    if estimator != "biased" and min(m, n) < 2:
        raise ValueError(f"{estimator} MMD needs at least 2 samples per set, got {m} and {n}")
    if min(m, n) < 1:
        raise ValueError("MMD of an empty set")
    centre = np.concatenate([x, y], axis=-2).mean(axis=-2, keepdims=True)  # distances unchanged
    x, y = x - centre, y - centre
    dxx, dyy, dxy = _sq_dists(x, x, same=True), _sq_dists(y, y, same=True), _sq_dists(x, y)
    if m == n:  # the paired diagonal enters the paired estimator: compute it exactly
        idx = np.arange(m)
        dxy[..., idx, idx] = ((x - y) ** 2).sum(-1)
    out = []
    for bw in np.asarray(bandwidths, np.float64):
        kxx, kyy, kxy = np.exp(-dxx / bw), np.exp(-dyy / bw), np.exp(-dxy / bw)
        sxx, syy, sxy = kxx.sum((-2, -1)), kyy.sum((-2, -1)), kxy.sum((-2, -1))
        if estimator == "biased":
            out.append(sxx / m**2 + syy / n**2 - 2.0 * sxy / (m * n))
            continue
        txx = np.trace(kxx, axis1=-2, axis2=-1)
        tyy = np.trace(kyy, axis1=-2, axis2=-1)
        if estimator == "unbiased":
            txy = np.trace(kxy, axis1=-2, axis2=-1)
            out.append((sxx - txx + syy - tyy - 2.0 * (sxy - txy)) / (m * (m - 1)))
        else:
            out.append((sxx - txx) / (m * (m - 1)) + (syy - tyy) / (n * (n - 1))
                       - 2.0 * sxy / (m * n))
    return np.stack(out, axis=-1)


def _sets(x, y) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    x = x.reshape(x.shape[0], -1) if x.ndim != 2 else x
    y = y.reshape(y.shape[0], -1) if y.ndim != 2 else y
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"MMD: sample dimensions differ ({x.shape[1]} vs {y.shape[1]})")
    return x, y


def _one_or_many(x, y, bw, estimator: str):
    x, y = _sets(x, y)
    bws = np.atleast_1d(np.asarray(bw, np.float64))
    vals = _mmd2_all(x, y, bws, estimator)
    return float(vals[0]) if np.ndim(bw) == 0 else vals


def mmd2_unbiased(x, y, bw):
    """SA-GCN paired unbiased MMD² (float for a scalar bw, array for a list of bandwidths)."""
    return _one_or_many(x, y, bw, "unbiased")


def mmd2_unbiased_mn(x, y, bw):
    """Gretton et al. 2012 eq. 3 unbiased MMD² for any m, n ≥ 2 (order-independent)."""
    return _one_or_many(x, y, bw, "unbiased_mn")


def mmd2_biased(x, y, bw):
    """Biased (V-statistic) MMD²: mean(Kxx) + mean(Kyy) − 2 mean(Kxy)."""
    return _one_or_many(x, y, bw, "biased")


# -- variants --------------------------------------------------------------------------------------
def reduce_bandwidths(values, variant: MMDVariant) -> float:
    """Aggregate per-bandwidth values (already rooted if the variant roots) as the variant says."""
    v = np.maximum(np.asarray(values, np.float64), 0.0)  # references start their maximum at 0
    if variant.aggregate == "max":
        return float(v.max())
    return float(np.maximum.accumulate(v).mean())


def _per_bandwidth(x: np.ndarray, y: np.ndarray, variant: MMDVariant) -> np.ndarray:
    """(..., B) per-bandwidth values, square-rooted (after clipping at 0) when the variant roots."""
    vals = _mmd2_all(x, y, variant.bandwidths, variant.estimator)
    return np.sqrt(np.maximum(vals, 0.0)) if variant.sqrt else vals


def mmd(x, y, variant: MMDVariant = SA_GCN) -> float:
    """MMD of two sets of vectors x (m, D) and y (n, D) (higher-d samples are flattened)."""
    x, y = _sets(x, y)
    return reduce_bandwidths(_per_bandwidth(x, y, variant), variant)


def _sequences(real, gen) -> tuple[np.ndarray, np.ndarray]:
    r, g = np.asarray(real, np.float64), np.asarray(gen, np.float64)
    if r.ndim < 3 or g.ndim < 3:
        raise ValueError(f"MMD-A/S expect (N, T, ...) sequences, got {r.shape} and {g.shape}")
    r, g = r.reshape(r.shape[0], r.shape[1], -1), g.reshape(g.shape[0], g.shape[1], -1)
    if r.shape[1:] != g.shape[1:]:
        raise ValueError(f"MMD-A/S: real and generated frames/dims differ: {r.shape[1:]} vs "
                         f"{g.shape[1:]} (crop or resample first)")
    return r, g


def mmd_a(real, gen, variant: MMDVariant = SA_GCN) -> float:
    """MMD-A: per-frame MMD between the poses at frame t, averaged over t, then reduced over bandwidths.

    For rooting variants the root is taken per frame before averaging (as SA-GCN does).
    """
    r, g = _sequences(real, gen)
    per_frame = _per_bandwidth(r.transpose(1, 0, 2), g.transpose(1, 0, 2), variant)  # (T, B)
    return reduce_bandwidths(per_frame.mean(axis=0), variant)


def mmd_s(real, gen, variant: MMDVariant = SA_GCN) -> float:
    """MMD-S: MMD between whole flattened sequences (T·D vectors)."""
    r, g = _sequences(real, gen)
    return mmd(r.reshape(r.shape[0], -1), g.reshape(g.shape[0], -1), variant)


# -- class-conditional protocol --------------------------------------------------------------------
NORMALISATIONS = ("none", "root_relative", "first_frame_root")
FRAME_MODES = ("crop", "resample")
SELECTIONS = ("random", "first")


def _resample(seqs: np.ndarray, frames: int) -> np.ndarray:
    """Linear interpolation of (N, T, D) sequences to ``frames`` evenly spaced samples of [0, T−1]."""
    t = seqs.shape[1]
    pos = np.linspace(0.0, t - 1, frames)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, t - 1)
    w = (pos - lo)[None, :, None]
    return seqs[:, lo] * (1.0 - w) + seqs[:, hi] * w


def _frames(seqs: np.ndarray, frames: int, frame_mode: str, which: str) -> np.ndarray:
    if frame_mode == "crop":
        if seqs.shape[1] < frames:
            raise ValueError(f"class_conditional_mmd: {which} has {seqs.shape[1]} frames, fewer than "
                             f"frames={frames} (use frame_mode='resample')")
        return seqs[:, :frames]
    return seqs if seqs.shape[1] == frames else _resample(seqs, frames)


def _normalise(seqs: np.ndarray, normalise: str, root_joint: int) -> np.ndarray:
    if normalise == "none":
        return seqs
    n, t, d = seqs.shape
    if d % 3:
        raise ValueError(f"class_conditional_mmd: normalise={normalise!r} needs (J, 3) joints, "
                         f"got {d} values per frame")
    joints = seqs.reshape(n, t, d // 3, 3)
    root = joints[:, :, root_joint:root_joint + 1] if normalise == "root_relative" \
        else joints[:, :1, root_joint:root_joint + 1]
    return (joints - root).reshape(n, t, d)


def _rng(rng) -> tuple[np.random.Generator, object]:
    if isinstance(rng, np.random.Generator):
        return rng, "caller Generator"
    seed = 0 if rng is None else int(rng)
    return np.random.default_rng(seed), seed


def _pick(n: int, m: int, select: str, rng: np.random.Generator) -> np.ndarray:
    if m >= n:
        return np.arange(n)
    if select == "first":
        return np.arange(m)
    return np.sort(rng.choice(n, m, replace=False))


def class_conditional_mmd(real, real_labels, gen, gen_labels, variant: MMDVariant = SA_GCN,
                          mode: str = "a", per_class: int | None = None, frames: int | None = None,
                          normalise: str = "none", rng=None, *, frame_mode: str = "crop",
                          root_joint: int = 0, units_scale: float = 1.0, select: str = "random",
                          equalise: bool = True, skip_missing: bool = False) -> dict:
    """MMD per class between real and generated (N, T, J, 3) or (N, T, D) joints, then the class mean.

    Per class c (sorted labels): n_real and n_gen samples; with ``equalise`` both are cut to
    min(n_real, n_gen) (required by the paired ``unbiased`` estimator; DSAG's code also needs equal
    sizes), then to ``per_class`` if given (SA-GCN 2000, Kinetic-GAN 100). Cuts keep ``select`` =
    "random" (``rng.choice`` without replacement, order kept; ``rng`` an int seed, a Generator, or
    None = seed 0) or "first" (SA-GCN). Real sample i is paired with generated sample i.
    Frames: ``frames`` None = the shorter of the two arrays' T, by cropping; else ``frame_mode``
    "crop" (first ``frames``) or "resample" (linear). ``normalise``: none | root_relative (subtract
    the root joint per frame) | first_frame_root (subtract frame 0's root); ``units_scale``
    multiplies coordinates afterwards (1000 = metres to mm; it changes which bandwidth wins).
    Every setting is recorded in the returned dict.
    """
    if mode not in ("a", "s"):
        raise ValueError(f"class_conditional_mmd: mode must be 'a' or 's', got {mode!r}")
    for val, allowed, key in ((normalise, NORMALISATIONS, "normalise"),
                              (frame_mode, FRAME_MODES, "frame_mode"), (select, SELECTIONS, "select")):
        if val not in allowed:
            raise ValueError(f"class_conditional_mmd: {key} must be one of {allowed}, got {val!r}")
    r, g = np.asarray(real, np.float64), np.asarray(gen, np.float64)
    if r.ndim < 3 or g.ndim < 3:
        raise ValueError(f"class_conditional_mmd: expected (N, T, ...) joints, got {r.shape}, {g.shape}")
    r, g = r.reshape(r.shape[0], r.shape[1], -1), g.reshape(g.shape[0], g.shape[1], -1)
    rl, gl = np.asarray(real_labels), np.asarray(gen_labels)
    if rl.shape != (r.shape[0],) or gl.shape != (g.shape[0],):
        raise ValueError("class_conditional_mmd: one label per sequence is required "
                         f"(real {rl.shape} for {r.shape[0]}, gen {gl.shape} for {g.shape[0]})")
    source_frames = {"real": int(r.shape[1]), "gen": int(g.shape[1])}
    n_frames = int(frames) if frames is not None else min(r.shape[1], g.shape[1])
    f_mode = frame_mode if frames is not None else "crop"
    r = _normalise(_frames(r, n_frames, f_mode, "real"), normalise, root_joint) * units_scale
    g = _normalise(_frames(g, n_frames, f_mode, "gen"), normalise, root_joint) * units_scale

    classes = sorted(set(rl.tolist()) | set(gl.tolist()))
    missing = [c for c in classes if c not in set(rl.tolist()) or c not in set(gl.tolist())]
    if missing and not skip_missing:
        raise ValueError(f"class_conditional_mmd: classes {missing} lack real or generated samples "
                         f"(pass skip_missing=True to leave them out)")
    generator, rng_record = _rng(rng)
    fn = mmd_a if mode == "a" else mmd_s
    per, counts, available = {}, {}, {}
    for c in (c for c in classes if c not in missing):
        ri, gi = np.flatnonzero(rl == c), np.flatnonzero(gl == c)
        available[str(c)] = {"real": int(ri.size), "gen": int(gi.size)}
        mr, mg = (min(ri.size, gi.size),) * 2 if equalise else (ri.size, gi.size)
        if per_class is not None:
            mr, mg = min(mr, per_class), min(mg, per_class)
        ri, gi = ri[_pick(ri.size, mr, select, generator)], gi[_pick(gi.size, mg, select, generator)]
        counts[str(c)] = {"real": int(ri.size), "gen": int(gi.size)}
        try:
            per[str(c)] = fn(r[ri], g[gi], variant)
        except ValueError as exc:
            raise ValueError(f"class_conditional_mmd: class {c!r}: {exc}") from exc
    if not per:
        raise ValueError("class_conditional_mmd: no class has both real and generated samples")
    return {"metric": f"mmd_{mode}", "variant": variant.to_dict(),
            "mean": float(np.mean(list(per.values()))),
            "per_class": per, "counts": counts, "available": available,
            "classes": [c for c in classes if c not in missing], "skipped_classes": missing,
            "per_class_cap": per_class, "equalise": equalise, "select": select, "rng": rng_record,
            "frames": n_frames, "frame_mode": f_mode, "source_frames": source_frames,
            "normalise": normalise, "root_joint": root_joint, "units_scale": float(units_scale)}
