"""DSAG finger single-axis refinement (research notes ``models_dsag_umcvae.md`` §1.4).

Each of the 30 hand joints 22..51 is modelled as turning about one fixed axis ``u``: a median axis
is pooled over the frames of a scope (dataset or the release's batches of 100 sequences), then each
frame's matrix is replaced by ``R(u, theta) = cos(theta) I + sin(theta) [u]x + (1 - cos(theta)) u u^T``
with the angle that fits the target's first two columns (the interleaved-column 6D, §1.5).

Axis methods: ``released`` (component-wise medians of elevation and azimuth, float32, as the
release) and ``robust`` (hemisphere folding around the principal axis, tiny rotations skipped,
weighted medians in a tangent frame: no azimuth wrap). Angle modes: ``closed`` (exact
``atan2(B, A)``), ``paper`` (jaxopt gradient descent on the same per-frame loss) and ``released``
(the release's float32 GD on the batch-mean loss, including its frame off-by-one).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from stages.xpose.smoothing import N_BODY, _import_jaxopt, check_rotations, nearest_rotation

__all__ = [
    "HAND", "N_HAND", "ANGLE_MODES", "AXIS_METHODS", "MIN_ANGLE_DEG", "AxisSamples", "FingerResult",
    "rotation_vectors", "released_valid", "axis_samples", "pool_samples", "axes_from_samples",
    "median_axes", "median_axes_pooled", "batch_median_axes", "released_polar_medians",
    "rodrigues", "fit_angles_closed", "fit_angles_paper", "fit_angles_released", "refine_fingers",
]

HAND = slice(N_BODY, N_BODY + 30)   # joints 22..51 (models_dsag_umcvae.md §1.4)
N_HAND = 30
ANGLE_MODES = ("closed", "paper", "released")
AXIS_METHODS = ("robust", "released")
MIN_ANGLE_DEG = 5.0     # robust axis: rotations smaller than this carry no usable axis
MIN_SAMPLES = 3         # ... unless fewer than this many are larger (then all non-zero ones count)
RELEASED_BATCH = 100    # the release's batch_size (§1.3)
PAPER_STEPSIZE = 0.2    # jaxopt step for the per-frame loss; its curvature is <= ~4 (docs)


# --------------------------------------------------------------------------------------------------
# rotation vectors
# --------------------------------------------------------------------------------------------------

def rotation_vectors(R, *, project: bool = True) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (float64, angle in [0, pi]) of the nearest rotations to ``R``.

    ``R`` ``(..., 3, 3)`` need not be orthonormal: it is projected to the nearest rotation first
    (:func:`~stages.xpose.smoothing.nearest_rotation`, the SVD projection), which is what
    ``cv2.Rodrigues`` does; ``project=False`` skips that for matrices already orthonormal. The log
    map goes through the quaternion (largest-pivot selection), so it is accurate near 0 and near pi.
    """
    Q = nearest_rotation(R) if project else np.asarray(R, dtype=np.float64)
    q00, q01, q02 = Q[..., 0, 0], Q[..., 0, 1], Q[..., 0, 2]
    q10, q11, q12 = Q[..., 1, 0], Q[..., 1, 1], Q[..., 1, 2]
    q20, q21, q22 = Q[..., 2, 0], Q[..., 2, 1], Q[..., 2, 2]
    tr = q00 + q11 + q22
    d1, d2, d3 = q21 - q12, q02 - q20, q10 - q01
    s01, s02, s12 = q01 + q10, q02 + q20, q12 + q21
    t0, t1, t2, t3 = 1 + tr, 1 + q00 - q11 - q22, 1 - q00 + q11 - q22, 1 - q00 - q11 + q22
    # 4 q_p q for pivot p = w, x, y, z; the pivot with the largest diagonal term is best conditioned
    pivot = np.argmax(np.stack([tr, q00, q11, q22], -1), axis=-1)
    q = np.stack([np.choose(pivot, (t0, d1, d2, d3)), np.choose(pivot, (d1, t1, s01, s02)),
                  np.choose(pivot, (d2, s01, t2, s12)), np.choose(pivot, (d3, s02, s12, t3))], -1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    n = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(n, q[..., 0])
    scale = np.where(n > 1e-12, angle / np.maximum(n, 1e-300), 2.0)
    return q[..., 1:] * scale[..., None]


def released_valid(valid: np.ndarray) -> np.ndarray:
    """The frames the release refines: ``valid`` minus the last frame index ``T - 1``.

    The release's ``getLength`` returns the index of the last frame that differs from its
    predecessor: the frame count for a zero-padded clip, but ``T - 1`` for a full-length one (an
    off-by-one; oracle README). For masks with trailing padding this equals dropping frame ``T - 1``.
    """
    out = np.array(valid, dtype=bool)
    if out.shape[-1]:
        out[..., -1] = False
    return out


# --------------------------------------------------------------------------------------------------
# median axes
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class AxisSamples:
    """Sufficient statistics for the median axes of one or more clips: the hand rotation vectors
    ``(n_frames, 30, 3)`` float32 of their valid frames, in clip-major then frame order. Pool
    clips with :func:`pool_samples` (a concatenation); both axis methods need only these."""

    rotvecs: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.rotvecs)


def axis_samples(R, valid=None) -> AxisSamples:
    """:class:`AxisSamples` of the valid frames of ``R`` ``(N, T, 52, 3, 3)``."""
    R, valid = check_rotations(R, valid)
    return AxisSamples(rotation_vectors(R[valid][:, HAND]).astype(np.float32))


def pool_samples(samples: Iterable[AxisSamples]) -> AxisSamples:
    """Concatenate per-clip samples (in the given order) into one pool."""
    parts = [s.rotvecs for s in samples]
    if not parts:
        return AxisSamples(np.zeros((0, N_HAND, 3), np.float32))
    return AxisSamples(np.concatenate(parts, axis=0))


def released_polar_medians(rotvecs: np.ndarray) -> np.ndarray:
    """``(30, 2)`` float32 component-wise medians (elevation, azimuth) of ``rotvecs`` ``(n, 30, 3)``.

    Elevation ``atan2(z, sqrt(x^2 + y^2))`` (a latitude), azimuth ``atan2(y, x)``; separate
    ``np.median`` in float32; no folding, no wrap handling, no weighting (release, §1.4).
    """
    v = np.asarray(rotvecs, dtype=np.float32)
    elev = np.arctan2(v[..., 2], np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2))
    azim = np.arctan2(v[..., 1], v[..., 0])
    return np.stack([np.median(elev, axis=0), np.median(azim, axis=0)], axis=-1).astype(np.float32)


def _polar_to_axis(elev_azim: np.ndarray) -> np.ndarray:
    e, a = elev_azim[..., 0].astype(np.float64), elev_azim[..., 1].astype(np.float64)
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """Lower weighted median (deterministic: stable sort)."""
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, 0.5 * cum[-1])])


def _tangent_basis(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.eye(3)[int(np.argmin(np.abs(c)))]
    e1 = np.cross(c, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def _recentre(a: np.ndarray, w: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Fold unit axes ``a`` onto ``c``'s hemisphere; weighted medians of their log-map coordinates."""
    a = np.where((a @ c)[:, None] < 0, -a, a)
    cos_psi = np.clip(a @ c, -1.0, 1.0)
    tangent = a - cos_psi[:, None] * c
    sin_psi = np.linalg.norm(tangent, axis=1)
    log = tangent * np.where(sin_psi > 1e-15, np.arccos(cos_psi) / np.maximum(sin_psi, 1e-300), 0.0)[:, None]
    e1, e2 = _tangent_basis(c)
    m = _weighted_median(log @ e1, w) * e1 + _weighted_median(log @ e2, w) * e2
    psi = np.linalg.norm(m)
    if psi < 1e-15:
        return c
    out = math.cos(psi) * c + math.sin(psi) * m / psi
    return out / np.linalg.norm(out)


def _robust_axis(v: np.ndarray, min_angle: float) -> np.ndarray:
    """Robust single axis of rotation vectors ``v`` ``(n, 3)`` float64 (see :func:`axes_from_samples`)."""
    theta = np.linalg.norm(v, axis=1)
    keep = theta >= min_angle
    if keep.sum() < MIN_SAMPLES:
        keep = theta > 0
    if not keep.any():
        return np.array([1.0, 0.0, 0.0])        # the joint never rotates: any axis fits
    vk, tk = v[keep], theta[keep]
    ref = np.linalg.eigh(vk.T @ vk)[1][:, -1]   # principal eigenvector of sum theta^2 a a^T
    mass = float(np.sum(vk @ ref))
    if mass < 0 or (mass == 0 and ref[np.flatnonzero(ref)[0]] < 0):
        ref = -ref                              # most rotation mass turns positively about u
    a = vk / tk[:, None]
    u = ref
    for _ in range(2):                          # median around a_ref, then once more around it
        u = _recentre(a, tk, u)
    return u if float(np.sum(vk @ u)) >= 0 else -u


def axes_from_samples(samples: AxisSamples, method: str = "robust",
                      min_angle_deg: float = MIN_ANGLE_DEG) -> np.ndarray:
    """``(30, 3)`` float64 unit median axes of pooled samples.

    * ``released``: :func:`released_polar_medians`, then the polar-to-Cartesian axis.
    * ``robust``: per joint, skip rotations below ``min_angle_deg`` (their axes are noise); take the
      principal eigenvector ``a_ref`` of ``sum theta^2 a a^T`` (sign: positive total rotation mass);
      fold every axis ``a -> -a`` into ``a_ref``'s hemisphere (the angle's sign flips with it); then
      the theta-weighted component-wise medians of the folded axes' log-map coordinates in a tangent
      frame at ``a_ref`` give the axis, re-centred once. The tangent frame is centred on the data, so
      the azimuth wrap at +-pi never arises.
    """
    if method not in AXIS_METHODS:
        raise ValueError(f"unknown axis method {method!r}; expected one of {', '.join(AXIS_METHODS)}")
    v = np.asarray(samples.rotvecs)
    if v.ndim != 3 or v.shape[1:] != (N_HAND, 3):
        raise ValueError(f"axis samples: expected rotation vectors (n, {N_HAND}, 3), got {v.shape}")
    if len(v) == 0:
        raise ValueError("median axes: no valid frames to pool")
    if method == "released":
        return _polar_to_axis(released_polar_medians(v))
    v64 = v.astype(np.float64)
    min_angle = math.radians(min_angle_deg)
    return np.stack([_robust_axis(v64[:, j], min_angle) for j in range(N_HAND)])


def median_axes(R, valid=None, method: str = "robust", min_angle_deg: float = MIN_ANGLE_DEG) -> np.ndarray:
    """``(30, 3)`` median axes of hand joints 22..51, pooled over all valid frames of ``R``."""
    return axes_from_samples(axis_samples(R, valid), method, min_angle_deg)


def median_axes_pooled(clips: Iterable[tuple[np.ndarray, np.ndarray | None]], method: str = "robust",
                       min_angle_deg: float = MIN_ANGLE_DEG) -> np.ndarray:
    """Dataset-scope axes from ``(R, valid)`` pairs (one clip or several each), pooled in order."""
    return axes_from_samples(pool_samples(axis_samples(R, v) for R, v in clips), method, min_angle_deg)


def batch_median_axes(R, valid=None, method: str = "released", batch_size: int = RELEASED_BATCH,
                      min_angle_deg: float = MIN_ANGLE_DEG) -> np.ndarray:
    """``(B, 30, 3)`` axes for consecutive batches of ``batch_size`` sequences (the release's scope)."""
    R, valid = check_rotations(R, valid)
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    out = []
    for start in range(0, len(R), batch_size):
        sl = slice(start, start + batch_size)
        try:
            out.append(median_axes(R[sl], valid[sl], method, min_angle_deg))
        except ValueError as exc:
            raise ValueError(f"batch of sequences {start}..{min(start + batch_size, len(R)) - 1}: {exc}") from None
    return np.stack(out) if out else np.zeros((0, N_HAND, 3))


# --------------------------------------------------------------------------------------------------
# angles about a fixed axis
# --------------------------------------------------------------------------------------------------

def _skew(u: np.ndarray) -> np.ndarray:
    z = np.zeros_like(u[..., 0])
    return np.stack([np.stack([z, -u[..., 2], u[..., 1]], -1),
                     np.stack([u[..., 2], z, -u[..., 0]], -1),
                     np.stack([-u[..., 1], u[..., 0], z], -1)], -2)


def rodrigues(axes, angles) -> np.ndarray:
    """``R(u, theta)`` ``(..., 3, 3)`` float64 for unit ``axes`` ``(..., 3)`` and ``angles`` ``(...)``."""
    u = np.asarray(axes, dtype=np.float64)
    t = np.asarray(angles, dtype=np.float64)[..., None, None]
    uu = u[..., :, None] * u[..., None, :]
    return np.cos(t) * np.eye(3) + np.sin(t) * _skew(u) + (1.0 - np.cos(t)) * uu


def fit_angles_closed(S, axes) -> np.ndarray:
    """Angles ``(...)`` minimising ``||R(u, theta)[:, :2] - S[:, :2]||^2`` exactly.

    ``R(u, theta)[:, :2] = cos(theta) P + sin(theta) K + (u u^T)[:, :2]`` with ``P = (I - u u^T)[:, :2]``
    and ``K = [u]x[:, :2]``. ``<P, K> = 0``, ``||P||^2 = ||K||^2 = 1 + u_z^2`` and ``u u^T`` is
    orthogonal to both, so the loss is ``const - 2 (A cos(theta) + B sin(theta))`` with
    ``A = <P, S[:, :2]>``, ``B = <K, S[:, :2]>``: the unique minimiser is ``atan2(B, A)`` (signed).
    ``S`` ``(..., 3, 3)`` need not be orthonormal; ``axes`` broadcasts against ``S[..., 0]``.
    """
    S = np.asarray(S, dtype=np.float64)[..., :, :2]
    u = np.asarray(axes, dtype=np.float64)
    P = (np.eye(3) - u[..., :, None] * u[..., None, :])[..., :, :2]
    K = _skew(u)[..., :, :2]
    return np.arctan2(np.sum(K * S, axis=(-2, -1)), np.sum(P * S, axis=(-2, -1)))


@functools.lru_cache(maxsize=8)
def _paper_angle_runner(iterations: int, stepsize: float):
    """Jitted ``jaxopt.GradientDescent`` run for the per-frame 6D angle loss (cached)."""
    import jax
    import jax.numpy as jnp

    jaxopt = _import_jaxopt()

    def loss(theta, target, u):
        c, s = jnp.cos(theta)[..., None, None], jnp.sin(theta)[..., None, None]
        uu = u[..., :, None] * u[..., None, :]
        zero = jnp.zeros_like(u[..., 0])
        K = jnp.stack([jnp.stack([zero, -u[..., 2], u[..., 1]], -1),
                       jnp.stack([u[..., 2], zero, -u[..., 0]], -1),
                       jnp.stack([-u[..., 1], u[..., 0], zero], -1)], -2)
        R = c * jnp.eye(3) + s * K + (1.0 - c) * uu
        return jnp.sum((R[..., :, :2] - target[..., :, :2]) ** 2)

    solver = jaxopt.GradientDescent(fun=loss, stepsize=stepsize, acceleration=False, maxiter=iterations,
                                    tol=0.0, implicit_diff=False)
    return jax.jit(lambda t, s, u: solver.run(t, s, u).params)


def fit_angles_paper(S, axes, init, *, iterations: int = 100, stepsize: float = PAPER_STEPSIZE,
                     chunk: int = 65536) -> np.ndarray:
    """The closed-form's loss minimised by ``jaxopt.GradientDescent`` (float64) for each frame.

    ``S`` ``(M, 30, 3, 3)``, ``axes`` ``(30, 3)`` or ``(M, 30, 3)``, ``init`` ``(M, 30)`` (the caller
    passes the signed projection ``v . u`` of the rotation vector). The loss is the sum over frames, so
    each angle follows its own gradient. Its curvature at the minimum is ``2 sqrt(A^2 + B^2) <= ~4``,
    so the fixed step 0.2 is stable and contracts by ``|1 - 0.4 sqrt(A^2+B^2)|`` per iteration.
    Frames are processed ``chunk`` at a time (padded, so jax compiles once).
    """
    S = np.asarray(S, dtype=np.float64)
    M = len(S)
    axes = np.broadcast_to(np.asarray(axes, dtype=np.float64), (M, N_HAND, 3))
    init = np.asarray(init, dtype=np.float64)
    if M == 0 or iterations <= 0:
        return init.copy()

    import jax
    import jax.numpy as jnp

    size = min(chunk, M)
    out = np.empty((M, N_HAND))
    with jax.enable_x64(True):
        run = _paper_angle_runner(int(iterations), float(stepsize))
        for start in range(0, M, size):
            n = min(size, M - start)
            th = np.zeros((size, N_HAND))
            tg = np.broadcast_to(np.eye(3), (size, N_HAND, 3, 3)).copy()
            ax = np.zeros((size, N_HAND, 3))
            ax[..., 0] = 1.0
            th[:n], tg[:n], ax[:n] = init[start:start + n], S[start:start + n], axes[start:start + n]
            out[start:start + n] = np.asarray(run(jnp.asarray(th), jnp.asarray(tg), jnp.asarray(ax)))[:n]
    return out


def fit_angles_released(S, axes, init, *, iterations: int = 100, lr: float = 10.0,
                        mean_over: int | None = None) -> np.ndarray:
    """The release's angle GD, float32: ``iterations`` steps of size ``lr`` on the MEAN over
    (M frames x 3 rows x 2 columns) of ``(R(u, a)[:, :2] - S[:, :2])^2`` with
    ``R = I + sin(a) K + (1 - cos(a)) K^2``, ``K`` = skew(u) cast to float32.

    ``S`` ``(M, 30, 3, 3)`` (the smoothed matrices themselves, not projected), ``axes`` ``(30, 3)``,
    ``init`` ``(M, 30)``; each joint's mean is over its own M frames, so every angle moves by at most
    ``~40 / M`` rad per step. The gradient ``2/(6M) (cos a <D, K> + sin a <D, K^2>)``, with ``D`` the
    residual block, is expanded into per-frame inner products, all in float32. ``mean_over``: the
    M of the mean when ``S`` is only part of the pooled frames (a pipeline stage refines one clip of
    a release batch at a time; every frame's step depends on the others only through M).
    """
    S2 = np.asarray(S, dtype=np.float32)[..., :, :2]
    M = len(S2) if mean_over is None else int(mean_over)
    a = np.array(init, dtype=np.float32)
    if len(S2) == 0:
        return a
    K = _skew(np.asarray(axes, dtype=np.float32)).astype(np.float32)      # (30, 3, 3)
    K1, K2 = K[..., :, :2], np.matmul(K, K)[..., :, :2]
    eye = np.eye(3, dtype=np.float32)[:, :2]

    def dot(x, y):
        return np.sum(x * y, axis=(-2, -1), dtype=np.float32)

    # <D, K1> = <I, K1> + s <K1, K1> + (1 - c) <K2, K1> - <S, K1>, and the same against K2
    base1, base2 = dot(eye, K1) - dot(S2, K1), dot(eye, K2) - dot(S2, K2)  # (M, 30)
    k11, k21, k22 = dot(K1, K1), dot(K2, K1), dot(K2, K2)                  # (30,)
    scale = np.float32(2.0) / np.float32(M * 6)
    lr32, one = np.float32(lr), np.float32(1.0)
    for _ in range(int(iterations)):
        s, c = np.sin(a), np.cos(a)
        d1 = base1 + s * k11 + (one - c) * k21
        d2 = base2 + s * k21 + (one - c) * k22
        a = a - lr32 * (scale * (c * d1 + s * d2))
    return a


def _rodrigues_released(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The release's ``I + sin(a) K + (1 - cos(a)) K^2`` in float32."""
    K = _skew(np.asarray(axes, dtype=np.float32)).astype(np.float32)
    s, c = np.sin(angles)[..., None, None], np.cos(angles)[..., None, None]
    return np.eye(3, dtype=np.float32) + s * K + (np.float32(1) - c) * np.matmul(K, K)


# --------------------------------------------------------------------------------------------------
# public entry
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FingerResult:
    """Refined rotations and the report of :func:`refine_fingers`.

    ``rotmats`` float32, the input's shape (body joints and unrefined frames bit-identical to the
    input cast to float32); ``axes`` ``(30, 3)`` (the first batch's with ``scope="batch"``);
    ``batch_axes`` ``(B, 30, 3)``; ``angles`` / ``angles_init`` ``(N, T, 30)`` float32, NaN where not
    refined; ``refined`` ``(N, T)`` bool; per-joint ``geodesic_rms_deg`` ``(30,)`` (RMS angle
    between refined and the nearest rotation of the input) and ``fit_loss`` ``(30,)`` (mean over
    refined frames x 3 x 2 of the squared 6D difference, the release's printed loss).
    """

    rotmats: np.ndarray
    axes: np.ndarray
    batch_axes: np.ndarray
    angles: np.ndarray
    angles_init: np.ndarray
    refined: np.ndarray
    geodesic_rms_deg: np.ndarray
    fit_loss: np.ndarray
    mode: str
    meta: dict = field(default_factory=dict)


def _geodesic_deg(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Angle (degrees) between rotations ``A`` and ``Q`` (both orthonormal), (..., 3, 3) -> (...).

    ``atan2(sin, cos)`` of the relative rotation: ``sin`` from its antisymmetric part, ``cos`` from
    its trace; accurate at all angles.
    """
    rel = np.swapaxes(A, -1, -2) @ Q
    anti = np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                     rel[..., 1, 0] - rel[..., 0, 1]], -1)
    cos = 0.5 * (rel[..., 0, 0] + rel[..., 1, 1] + rel[..., 2, 2] - 1.0)
    return np.degrees(np.arctan2(0.5 * np.linalg.norm(anti, axis=-1), cos))


def refine_fingers(R, valid=None, *, mode: str = "closed", axis_method: str | None = None, axes=None,
                   scope: str | None = None, batch_size: int = RELEASED_BATCH, iterations: int = 100,
                   lr: float = 10.0, paper_stepsize: float = PAPER_STEPSIZE,
                   min_angle_deg: float = MIN_ANGLE_DEG, pooled_frames: int | None = None) -> FingerResult:
    """Single-axis refinement of hand joints 22..51 of ``R`` ``(N, T, 52, 3, 3)``.

    ``mode``: ``closed`` (default), ``paper`` or ``released`` (see the module docstring).
    ``axis_method`` defaults to ``released`` for ``mode="released"`` and ``robust`` otherwise;
    ``scope`` (``dataset`` = all given sequences, ``batch`` = consecutive batches of ``batch_size``)
    defaults to ``batch`` for ``released`` and ``dataset`` otherwise. ``axes`` ``(30, 3)``, when
    given, is used for every frame instead (e.g. dataset axes from :func:`median_axes_pooled`).
    Refined frames: ``valid``, minus frame ``T - 1`` in released mode (:func:`released_valid`).
    ``pooled_frames`` (released mode, with ``axes``): the frame count of the whole release batch the
    given sequences belong to, the M of its mean loss (default: the frames given here).
    """
    if mode not in ANGLE_MODES:
        raise ValueError(f"unknown finger mode {mode!r}; expected one of {', '.join(ANGLE_MODES)}")
    axis_method = axis_method or ("released" if mode == "released" else "robust")
    scope = scope or ("batch" if mode == "released" else "dataset")
    if axis_method not in AXIS_METHODS:
        raise ValueError(f"unknown axis method {axis_method!r}; expected one of {', '.join(AXIS_METHODS)}")
    if scope not in ("dataset", "batch"):
        raise ValueError(f"unknown scope {scope!r}; expected 'dataset' or 'batch'")
    R, valid = check_rotations(R, valid)
    N, T = valid.shape
    refined = released_valid(valid) if mode == "released" else valid.copy()
    if axes is not None:
        axes = np.asarray(axes, dtype=np.float64)
        if axes.shape != (N_HAND, 3):
            raise ValueError(f"axes: expected shape ({N_HAND}, 3), got {axes.shape}")
        axes = axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    step = N if scope == "dataset" else int(batch_size)
    if step < 1 and N:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    out = np.array(R, dtype=np.float32)
    angles = np.full((N, T, N_HAND), np.nan, dtype=np.float32)
    angles_init = np.full((N, T, N_HAND), np.nan, dtype=np.float32)
    geo_sq, fit_sq = np.zeros(N_HAND), np.zeros(N_HAND)
    batch_axes, frames = [], []
    for start in range(0, N, max(step, 1)):
        sl = slice(start, start + step)
        mask = refined[sl]
        S = np.asarray(R[sl][mask][:, HAND], dtype=np.float64)               # (M, 30, 3, 3)
        Q = nearest_rotation(S)
        v = rotation_vectors(Q, project=False)
        if axes is not None:
            u = axes
        else:
            try:
                u = axes_from_samples(AxisSamples(v.astype(np.float32)), axis_method, min_angle_deg)
            except ValueError as exc:
                raise ValueError(f"sequences {start}..{min(start + step, N) - 1}: {exc}") from None
        if mode == "released":
            init = np.linalg.norm(v, axis=-1).astype(np.float32)
            theta = fit_angles_released(S, u, init, iterations=iterations, lr=lr, mean_over=pooled_frames)
            block = _rodrigues_released(u, theta)
        else:
            init = np.sum(v * u, axis=-1)                                    # signed projection
            if mode == "closed":
                theta = fit_angles_closed(S, u)
            else:
                theta = fit_angles_paper(S, u, init, iterations=iterations, stepsize=paper_stepsize)
            block = rodrigues(u, theta)
        out[sl][:, :, HAND][mask] = block
        angles[sl][mask] = theta
        angles_init[sl][mask] = init
        got = block.astype(np.float32).astype(np.float64)                  # as written
        geo_sq += np.sum(_geodesic_deg(block.astype(np.float64), Q) ** 2, axis=0)
        fit_sq += np.sum((got[..., :2] - S[..., :2]) ** 2, axis=(0, 2, 3))
        batch_axes.append(u)
        frames.append(int(mask.sum()))
    batch_axes = np.stack(batch_axes) if batch_axes else np.zeros((0, N_HAND, 3))
    total = int(refined.sum())
    geo = np.sqrt(geo_sq / total) if total else np.full(N_HAND, np.nan)
    fit = fit_sq / (6 * total) if total else np.full(N_HAND, np.nan)
    meta = {"mode": mode, "axis_method": "given" if axes is not None else axis_method, "scope": scope,
            "batch_size": step, "frames_per_batch": frames, "refined_frames": int(refined.sum()),
            "iterations": int(iterations)}
    if mode == "released":
        meta["lr"] = lr
    if mode == "paper":
        meta["stepsize"] = paper_stepsize
    if axis_method == "robust" and axes is None:
        meta["min_angle_deg"] = min_angle_deg
    first = batch_axes[0] if len(batch_axes) else np.full((N_HAND, 3), np.nan)
    return FingerResult(out, first, batch_axes, angles, angles_init, refined, geo, fit, mode, meta)
