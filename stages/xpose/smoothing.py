"""DSAG temporal smoothing of rotation-matrix sequences (research notes ``models_dsag_umcvae.md`` §1.3).

Input everywhere: rotations ``R`` ``(N, T, 52, 3, 3)`` (joints 0-21 body, 22-51 hands, dsag52 order)
and a validity mask ``valid`` ``(N, T)`` (True = real frame; default: all frames valid).

The release runs plain gradient descent on ``mean_n sum_t ||R[t+1] - R[t]||^2`` (body, plus 0.1 x the
same for the hands) with lr 10 for 100 iterations. Per matrix entry, each iteration is the diffusion
step ``x <- x - a L x`` with ``a = 2 lr lambda / N`` (N = sequences in the batch) and L the free-end
1-D Laplacian over time, i.e. the kernel ``[a, 1 - 2a, a]``. Modes:

* ``released``: exactly that, in float32, on all frames (no mask), N = the batch size; refuses
  (``ValueError``) an empty batch and any batch whose step exceeds 0.5 (where the release diverges).
* ``paper``: the same operator with the step fixed at ``2 lr lambda / 100`` (0.2 body, 0.02 hands),
  per sequence and masked (differences only between adjacent valid frames; each valid run has free
  ends; padded frames are returned unchanged), solved with ``jaxopt.GradientDescent`` in float64.
* ``closed``: the same masked operator in closed form, ``(I - a L)^k`` formed once per distinct mask
  and applied by one matrix product (a vectorised stencil for long clips); equals ``paper`` to ~1e-12.
* ``fidelity``: the exact minimiser of ``mu ||x - x0||^2 + k a sum_t (x[t+1] - x[t])^2`` per entry,
  i.e. ``(I + (k a / mu) L) x = x0`` (a tridiagonal SPD system). At ``mu = 1`` its kernel has the
  same variance (``2 k a`` frames^2) as the ``paper`` kernel, but it is a fixed point: it cannot drift
  with the iteration count and never diverges.

After ``paper``/``closed``/``fidelity`` the valid frames are projected to the nearest rotation (the
SVD projection, det +1; :func:`nearest_rotation`) unless ``orthonormalise=False``. Results are float32.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "MODES", "REFERENCE_BATCH", "N_JOINTS", "N_BODY", "SmoothResult", "smooth", "smooth_released",
    "smooth_paper", "smooth_closed", "smooth_fidelity", "effective_steps", "jitter_energy",
    "predicted_jitter_reduction", "check_rotations", "nearest_rotation", "DEFAULT_FIDELITY",
]

MODES = ("released", "paper", "closed", "fidelity")
REFERENCE_BATCH = 100   # the release's batch_size (models_dsag_umcvae.md §1.3)
N_JOINTS = 52           # dsag52: body 0-21, hands 22-51
N_BODY = 22
MAX_STABLE_STEP = 0.5   # [a, 1-2a, a] is a convex (non-amplifying) kernel for a <= 0.5
DEFAULT_FIDELITY = 1.0  # mu: same kernel variance as paper mode (see module docstring)
DENSE_MAX_FRAMES = 256  # closed mode forms (I - aL)^k densely up to this many frames


# --------------------------------------------------------------------------------------------------
# inputs and helpers
# --------------------------------------------------------------------------------------------------

def check_rotations(R, valid=None, *, name: str = "R") -> tuple[np.ndarray, np.ndarray]:
    """``R`` as a float array ``(N, T, 52, 3, 3)`` and ``valid`` as bool ``(N, T)`` (default all True)."""
    R = np.asarray(R)
    if R.dtype.kind != "f":
        raise ValueError(f"{name}: expected float rotation matrices, got dtype {R.dtype}")
    if R.ndim != 5 or R.shape[2:] != (N_JOINTS, 3, 3):
        raise ValueError(f"{name}: expected shape (N, T, {N_JOINTS}, 3, 3), got {R.shape}")
    if valid is None:
        valid = np.ones(R.shape[:2], dtype=bool)
    valid = np.asarray(valid)
    if valid.shape != R.shape[:2]:
        raise ValueError(f"{name}: valid mask must have shape {R.shape[:2]}, got {valid.shape}")
    if valid.dtype != bool:
        raise ValueError(f"{name}: valid mask must be boolean, got dtype {valid.dtype}")
    return R, valid


def effective_steps(lr: float, lambda_body: float, lambda_hand: float, batch: int) -> tuple[float, float]:
    """Diffusion steps ``2 lr lambda / batch`` (body, hand) that one GD iteration of the release takes."""
    return 2.0 * lr * lambda_body / batch, 2.0 * lr * lambda_hand / batch


def _joint_steps(a_body: float, a_hand: float) -> np.ndarray:
    steps = np.full(N_JOINTS, a_hand, dtype=np.float64)
    steps[:N_BODY] = a_body
    return steps


def _check_stable(a_body: float, a_hand: float, what: str) -> None:
    worst = max(a_body, a_hand)
    if not (0.0 <= worst <= MAX_STABLE_STEP):
        raise ValueError(f"{what}: effective diffusion step {worst:.4g} is outside [0, {MAX_STABLE_STEP}] "
                         f"(body {a_body:.4g}, hand {a_hand:.4g}); the iteration would diverge")


def _import_jaxopt():
    """``jaxopt``, without its import-time "no longer maintained" DeprecationWarning."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import jaxopt
    return jaxopt


def _pair_weights(valid: np.ndarray) -> np.ndarray:
    """``w[n, t] = valid[n, t] & valid[n, t+1]``: which adjacent frame pairs are coupled."""
    return valid[:, 1:] & valid[:, :-1]


def _entries64(R: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(N, T, 52, 9)`` float64 copy of ``R`` with padded frames zeroed (so they cannot bleed)."""
    x = np.array(R, dtype=np.float64).reshape(*R.shape[:3], 9)
    x[~valid] = 0.0
    return x


def _finish(x: np.ndarray, R: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Put the input's padded frames back and restore the (N, T, 52, 3, 3) shape (float64)."""
    out = x.reshape(R.shape)
    out[~valid] = R[~valid]
    return out


def _mask_groups(valid: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(mask (T,), sequence indices) for each distinct mask, in sorted (deterministic) order."""
    if len(valid) == 0:
        return []
    masks, inverse = np.unique(valid, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return [(masks[g], np.flatnonzero(inverse == g)) for g in range(len(masks))]


def _apply_per_mask(x: np.ndarray, valid: np.ndarray, steps: np.ndarray, solve) -> np.ndarray:
    """``solve(mask, step, X)`` on ``X`` (G, T, cols) for every (distinct mask, distinct step) group."""
    out = x.copy()
    groups = _mask_groups(valid)
    for step in np.unique(steps):
        joints = np.flatnonzero(steps == step)
        if np.array_equal(joints, np.arange(joints[0], joints[-1] + 1)):
            joints = slice(joints[0], joints[-1] + 1)                 # contiguous: a view, no gather
        for mask, seqs in groups:
            if len(groups) == 1:
                seqs = slice(None)
            block = x[seqs][:, :, joints]                             # (G, T, J, 9)
            Y = solve(mask, float(step), block.reshape(*block.shape[:2], -1))
            if isinstance(seqs, slice):
                out[seqs, :, joints] = Y.reshape(block.shape)
            else:
                out[np.ix_(seqs, np.arange(x.shape[1]), np.arange(52)[joints])] = Y.reshape(block.shape)
    return out


def _laplacian(mask: np.ndarray) -> np.ndarray:
    """Dense free-end Laplacian over the valid runs of one mask (rows of padded frames are zero)."""
    w = (mask[1:] & mask[:-1]).astype(np.float64)
    diag = np.zeros(len(mask))
    diag[:-1] += w
    diag[1:] += w
    return np.diag(diag) - np.diag(w, 1) - np.diag(w, -1)


# --------------------------------------------------------------------------------------------------
# the four modes (raw arrays; smooth() adds orthonormalisation, float32 and the report)
# --------------------------------------------------------------------------------------------------

def smooth_released(R, *, iterations: int = 100, lr: float = 10.0, lambda_body: float = 1.0,
                    lambda_hand: float = 0.1, batch_size: int | None = None,
                    part_of_batch: int | None = None) -> np.ndarray:
    """The release's smoothing loop, float32, all frames, batches of ``batch_size`` (default: all).

    ``part_of_batch``: ``R`` is part of one release batch of that many sequences (a pipeline stage
    smooths one clip at a time; sequences interact only through the N of the batch mean)."""
    R, _ = check_rotations(R)
    N = len(R)
    if part_of_batch is not None:
        if part_of_batch < N:
            raise ValueError(f"part_of_batch={part_of_batch} is smaller than the {N} sequences given")
        return _released_loop(R, [(0, N, int(part_of_batch))], iterations, lr, lambda_body, lambda_hand)
    if N == 0:
        raise ValueError("released smoothing of an empty batch: the released code crashes there "
                         "(NaN losses from the mean over 0 sequences, then a reshape error in "
                         "matrot2axisangle)")
    batch = N if batch_size is None else int(batch_size)
    if batch < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    chunks = [(start, min(batch, N - start), min(batch, N - start)) for start in range(0, N, batch)]
    return _released_loop(R, chunks, iterations, lr, lambda_body, lambda_hand)


def _released_loop(R: np.ndarray, chunks: list[tuple[int, int, int]], iterations: int, lr: float,
                   lambda_body: float, lambda_hand: float) -> np.ndarray:
    """The release's loop over ``chunks`` of (first sequence, sequences, N of the batch mean)."""
    for start, _, n in chunks:                        # refuse before computing anything
        a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, n)
        if max(a_body, a_hand) > MAX_STABLE_STEP:
            lam = max(lambda_body, lambda_hand)
            raise ValueError(
                f"released smoothing diverges for the batch of {n} sequences starting at sequence {start}: "
                f"the effective step 2*lr*lambda/N = 2*{lr:g}*{lam:g}/{n} = {max(a_body, a_hand):.4g} "
                f"exceeds {MAX_STABLE_STEP} (stable only for N >= {math.ceil(4 * lr * lam)}); the released "
                f"code amplifies noise without bound here. Use mode='paper' or 'closed' (batch-independent)")
    x = np.array(R, dtype=np.float32).reshape(*R.shape[:3], 9)
    for start, count, n in chunks:
        a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, n)
        a = _joint_steps(a_body, a_hand).astype(np.float32)[None, None, :, None]
        xb = x[start:start + count]
        for _ in range(iterations):                   # x <- x - a L x, L the free-end Laplacian
            d = xb[:, 1:] - xb[:, :-1]
            grad = np.zeros_like(xb)
            grad[:, :-1] -= d
            grad[:, 1:] += d
            xb -= a * grad
    return x.reshape(R.shape)


@functools.lru_cache(maxsize=8)
def _paper_runner(iterations: int):
    """Jitted ``jaxopt.GradientDescent`` run for the masked smoothing loss (cached per iteration count)."""
    import jax
    import jax.numpy as jnp

    jaxopt = _import_jaxopt()

    def loss(params, weights, joint_steps):
        d = params[:, 1:] - params[:, :-1]
        return 0.5 * jnp.sum(joint_steps[None, None, :, None] * weights[:, :, None, None] * d * d)

    solver = jaxopt.GradientDescent(fun=loss, stepsize=1.0, acceleration=False, maxiter=iterations,
                                    tol=0.0, implicit_diff=False)
    return jax.jit(lambda p, wt, st: solver.run(p, wt, st).params)


def smooth_paper(R, valid=None, *, iterations: int = 100, lr: float = 10.0, lambda_body: float = 1.0,
                 lambda_hand: float = 0.1, chunk: int = 256) -> np.ndarray:
    """Masked, batch-independent smoothing solved with ``jaxopt.GradientDescent`` in float64.

    The per-sequence loss ``sum_j a_j/2 sum_t w_t (x[t+1] - x[t])^2`` (``w_t`` = both frames valid) has
    gradient ``a_j L x``, so one jaxopt step of size 1 is one diffusion step. Sequences are processed
    ``chunk`` at a time (padded to one shape, so jax compiles once); the loss is separable, so the
    chunking does not change the result. x64 is enabled only inside ``jax.enable_x64`` (no global
    state is changed).
    """
    R, valid = check_rotations(R, valid)
    a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, REFERENCE_BATCH)
    _check_stable(a_body, a_hand, "paper smoothing")
    x = _entries64(R, valid)
    N, T = valid.shape
    if N == 0 or T < 2 or iterations <= 0:
        return _finish(x, R, valid)

    import jax
    import jax.numpy as jnp

    w = _pair_weights(valid).astype(np.float64)
    size = min(chunk, N)
    out = np.empty_like(x)
    with jax.enable_x64(True):
        run = _paper_runner(int(iterations))
        a = jnp.asarray(_joint_steps(a_body, a_hand))
        for start in range(0, N, size):
            n = min(size, N - start)
            xc = np.zeros((size,) + x.shape[1:])
            wc = np.zeros((size, T - 1))
            xc[:n], wc[:n] = x[start:start + n], w[start:start + n]
            out[start:start + n] = np.asarray(run(jnp.asarray(xc), jnp.asarray(wc), a))[:n]
    return _finish(out, R, valid)


def _diffuse(mask: np.ndarray, step: float, iterations: int, X: np.ndarray) -> np.ndarray:
    """``(I - step L_mask)^iterations`` applied along axis 1 of ``X`` (G, T, cols)."""
    T = len(mask)
    if T <= DENSE_MAX_FRAMES:
        op = np.linalg.matrix_power(np.eye(T) - step * _laplacian(mask), iterations)
        return np.matmul(op, X)
    w = (mask[1:] & mask[:-1]).astype(np.float64)[:, None] * step
    Y = X.copy()
    for _ in range(iterations):
        flux = w * (Y[:, 1:] - Y[:, :-1])
        Y[:, :-1] += flux
        Y[:, 1:] -= flux
    return Y


def smooth_closed(R, valid=None, *, iterations: int = 100, lr: float = 10.0, lambda_body: float = 1.0,
                  lambda_hand: float = 0.1) -> np.ndarray:
    """Closed form of ``paper``: ``(I - a L)^k`` per distinct mask, applied to all entries at once."""
    R, valid = check_rotations(R, valid)
    a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, REFERENCE_BATCH)
    _check_stable(a_body, a_hand, "closed smoothing")
    x = _entries64(R, valid)
    if len(x) == 0 or x.shape[1] < 2 or iterations <= 0:
        return _finish(x, R, valid)
    k = int(iterations)
    out = _apply_per_mask(x, valid, _joint_steps(a_body, a_hand), lambda m, s, X: _diffuse(m, s, k, X))
    return _finish(out, R, valid)


def smooth_fidelity(R, valid=None, *, fidelity: float = DEFAULT_FIDELITY, iterations: int = 100,
                    lr: float = 10.0, lambda_body: float = 1.0, lambda_hand: float = 0.1) -> np.ndarray:
    """Exact minimiser of ``mu ||x - x0||^2 + k a sum (x[t+1] - x[t])^2`` per entry (``mu = fidelity``).

    Solved per distinct mask as the tridiagonal SPD system ``(I + (k a / mu) L) x = x0`` (banded
    Cholesky). The solution is a convex combination of the input frames of the same valid run.
    """
    from scipy.linalg import solveh_banded

    R, valid = check_rotations(R, valid)
    mu = float(fidelity)
    if not (mu > 0 and math.isfinite(mu)):
        raise ValueError(f"fidelity weight mu must be a positive finite number, got {fidelity}")
    a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, REFERENCE_BATCH)
    if min(a_body, a_hand) < 0:
        raise ValueError(f"fidelity smoothing: negative smoothing weight (body {a_body}, hand {a_hand})")
    x = _entries64(R, valid)
    if len(x) == 0 or x.shape[1] < 2 or iterations <= 0:
        return _finish(x, R, valid)
    beta = _joint_steps(a_body, a_hand) * int(iterations) / mu

    def solve(mask, b, X):
        w = (mask[1:] & mask[:-1]).astype(np.float64)
        diag = np.ones(len(mask))
        diag[:-1] += b * w
        diag[1:] += b * w
        ab = np.zeros((2, len(mask)))
        ab[0, 1:] = -b * w
        ab[1] = diag
        G, T, C = X.shape
        Y = solveh_banded(ab, np.moveaxis(X, 1, 0).reshape(T, G * C), check_finite=False)
        return np.moveaxis(Y.reshape(T, G, C), 0, 1)

    return _finish(_apply_per_mask(x, valid, beta, solve), R, valid)


# --------------------------------------------------------------------------------------------------
# jitter report and white-noise prediction
# --------------------------------------------------------------------------------------------------

def jitter_energy(R, valid=None) -> dict[str, float]:
    """Sum of squared second differences over triples of consecutive valid frames (float64).

    Summed over sequences, the 9 matrix entries and the joints of each group: ``body`` (0-21),
    ``hand`` (22-51).
    """
    R, valid = check_rotations(R, valid)
    if R.shape[1] < 3 or len(R) == 0:
        return {"body": 0.0, "hand": 0.0}
    x = np.asarray(R, dtype=np.float64).reshape(*R.shape[:2], -1)
    triple = (valid[:, 2:] & valid[:, 1:-1] & valid[:, :-2]).astype(np.float64)
    d2 = x[:, 2:] - 2.0 * x[:, 1:-1]
    d2 += x[:, :-2]
    np.multiply(d2, d2, out=d2)
    e = np.einsum("nt,ntc->c", triple, d2).reshape(N_JOINTS, 9).sum(axis=1)
    return {"body": float(e[:N_BODY].sum()), "hand": float(e[N_BODY:].sum())}


def predicted_jitter_reduction(step: float, iterations: int) -> float:
    """Expected jitter-energy ratio (after / before) for white noise under ``iterations`` x [a, 1-2a, a].

    The kernel's frequency response is ``H(w) = (1 - 4 a sin^2(w/2))^k`` and the second difference's
    power response is ``16 sin^4(w/2)``, so for white noise the ratio is
    ``mean_w[16 sin^4(w/2) H(w)^2] / mean_w[16 sin^4(w/2)]`` with w uniform on [0, 2 pi) and
    ``mean_w[16 sin^4(w/2)] = 6``. The integrand is a trigonometric polynomial of degree 2k + 2, so
    the uniform (periodic trapezoid) rule with 2k + 3 or more nodes is exact. Holds for an infinite
    sequence; finite clips with free ends deviate by O(kernel width / T).
    """
    k = int(iterations)
    if k < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    nodes = 2 * k + 8
    s = np.sin(np.pi * np.arange(nodes) / nodes) ** 2        # sin^2(w/2), w = 2 pi m / nodes
    return float(np.mean(16.0 * s * s * (1.0 - 4.0 * step * s) ** (2 * k)) / 6.0)


# --------------------------------------------------------------------------------------------------
# public entry
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SmoothResult:
    """Smoothed rotations (float32, input shape) with the mode's parameters and a jitter report.

    ``jitter`` holds ``body_before``, ``body_after``, ``hand_before``, ``hand_after`` (sums of squared
    second differences, :func:`jitter_energy`) and the predicted white-noise ``*_predicted_ratio``.
    """

    rotmats: np.ndarray
    mode: str
    meta: dict = field(default_factory=dict)
    jitter: dict = field(default_factory=dict)

    def reduction(self) -> dict[str, float]:
        """Measured jitter ratio after / before per group (NaN where there was no jitter)."""
        return {g: (self.jitter[f"{g}_after"] / self.jitter[f"{g}_before"]
                    if self.jitter[f"{g}_before"] > 0 else float("nan")) for g in ("body", "hand")}


def nearest_rotation(M, *, chunk: int = 8192) -> np.ndarray:
    """Nearest rotation (Frobenius) to each ``(..., 3, 3)`` matrix, float64: the SVD projection
    ``U diag(1, 1, det(U V^T)) V^T`` (``stages.geometry.rotations.orthonormalise``).

    For ``det M > 0`` that is the orthogonal polar factor, computed here by the determinant-scaled
    Newton iteration ``X <- (X / z + z X^-T) / 2``, ``z = det(X)^(1/3)`` (quadratic convergence; about
    6 iterations to machine precision for smoothed rotations, ~6x faster than a batched 3x3 SVD).
    Matrices with ``det <= 0`` or that fail to converge go through the SVD instead.
    """
    from stages.geometry.rotations import orthonormalise

    M = np.asarray(M, dtype=np.float64)
    flat = M.reshape(-1, 9)
    out = np.empty_like(flat)
    eye = np.eye(3).reshape(9, 1)
    for start in range(0, len(flat), chunk):
        X = flat[start:start + chunk].T.copy()                      # (9, n): entries row-major
        n = X.shape[1]
        ok = np.ones(n, dtype=bool)
        cof = np.empty_like(X)
        final = False
        for _ in range(50):
            a, b, c, d, e, f, g, h, i = X
            np.subtract(e * i, f * h, out=cof[0]); np.subtract(f * g, d * i, out=cof[1])
            np.subtract(d * h, e * g, out=cof[2]); np.subtract(c * h, b * i, out=cof[3])
            np.subtract(a * i, c * g, out=cof[4]); np.subtract(b * g, a * h, out=cof[5])
            np.subtract(b * f, c * e, out=cof[6]); np.subtract(c * d, a * f, out=cof[7])
            np.subtract(a * e, b * d, out=cof[8])                     # cof = det * X^-T
            det = a * cof[0] + b * cof[1] + c * cof[2]
            ok &= det > 0
            if not ok.all():                                        # left to the SVD below
                X[:, ~ok], cof[:, ~ok] = eye, eye
                det[~ok] = 1.0
            z = np.cbrt(det)
            cof *= z / det
            cof += X / z
            cof *= 0.5                                              # the Newton update
            delta = np.abs(cof - X).max(initial=0.0)
            X, cof = cof, X
            if final:
                break
            final = delta < 1e-9                                    # quadratic: one more step suffices
        a, b, c, d, e, f, g, h, i = X
        err = np.max(np.abs([a * a + b * b + c * c - 1, d * d + e * e + f * f - 1, g * g + h * h + i * i - 1,
                             a * d + b * e + c * f, a * g + b * h + c * i, d * g + e * h + f * i]), axis=0,
                     initial=0.0)
        redo = ~ok | ~(err < 1e-12)
        R = X.T.reshape(-1, 3, 3)
        if redo.any():
            R[redo] = orthonormalise(flat[start:start + chunk][redo].reshape(-1, 3, 3))
        out[start:start + chunk] = R.reshape(-1, 9)
    return out.reshape(M.shape)


def _project_valid(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[valid] = nearest_rotation(x[valid])
    return out


def smooth(R, valid=None, *, mode: str = "paper", iterations: int = 100, lr: float = 10.0,
           lambda_body: float = 1.0, lambda_hand: float = 0.1, batch_size: int | None = None,
           fidelity: float = DEFAULT_FIDELITY, orthonormalise: bool = True,
           part_of_batch: int | None = None) -> SmoothResult:
    """Smooth ``R`` ``(N, T, 52, 3, 3)`` over time in one of :data:`MODES` (see the module docstring).

    ``valid`` is ignored by ``released`` (the release has no mask), and so are ``orthonormalise`` and
    ``fidelity``; ``batch_size`` applies to ``released`` only (default: all sequences in one batch),
    and so does ``part_of_batch`` (``R`` is part of one release batch of that many sequences).
    """
    if mode not in MODES:
        raise ValueError(f"unknown smoothing mode {mode!r}; expected one of {', '.join(MODES)}")
    R, valid = check_rotations(R, valid)
    used = np.ones_like(valid) if mode == "released" else valid
    if not np.isfinite(R[used]).all():
        raise ValueError(f"smoothing ({mode}): non-finite rotation values in "
                         f"{'frames' if mode == 'released' else 'valid frames'}")
    hyper = dict(iterations=iterations, lr=lr, lambda_body=lambda_body, lambda_hand=lambda_hand)
    meta: dict = {"mode": mode, "iterations": int(iterations), "lr": lr, "lambda_body": lambda_body,
                  "lambda_hand": lambda_hand, "sequences": len(R), "frames": int(R.shape[1])}
    if mode == "released":
        batch = len(R) if batch_size is None else int(batch_size)
        out = smooth_released(R, batch_size=batch, part_of_batch=part_of_batch, **hyper)
        valid = np.ones_like(valid)
        sizes = ([int(part_of_batch)] if part_of_batch is not None else
                 [min(batch, len(R) - s) for s in range(0, len(R), batch)])
        meta.update(batch_size=batch, batches=sizes,
                    steps=[dict(zip(("body", "hand"), effective_steps(lr, lambda_body, lambda_hand, n)))
                           for n in sizes],
                    orthonormalised=False, masked=False)
    else:
        a_body, a_hand = effective_steps(lr, lambda_body, lambda_hand, REFERENCE_BATCH)
        meta.update(batch_size=REFERENCE_BATCH, steps={"body": a_body, "hand": a_hand}, masked=True,
                    valid_frames=int(valid.sum()))
        if mode == "paper":
            out = smooth_paper(R, valid, **hyper)
            meta["solver"] = "jaxopt.GradientDescent(stepsize=1, acceleration=False), float64"
        elif mode == "closed":
            out = smooth_closed(R, valid, **hyper)
        else:
            out = smooth_fidelity(R, valid, fidelity=fidelity, **hyper)
            k = int(iterations)
            meta.update(fidelity_mu=float(fidelity),
                        beta={"body": k * a_body / fidelity, "hand": k * a_hand / fidelity})
        if orthonormalise:
            out = _project_valid(out, valid)
        meta["orthonormalised"] = bool(orthonormalise)
    before, after = jitter_energy(R, valid), jitter_energy(out, valid)
    jitter = {"body_before": before["body"], "body_after": after["body"],
              "hand_before": before["hand"], "hand_after": after["hand"]}
    if mode in ("paper", "closed"):
        jitter.update(body_predicted_ratio=predicted_jitter_reduction(meta["steps"]["body"], iterations),
                      hand_predicted_ratio=predicted_jitter_reduction(meta["steps"]["hand"], iterations))
    return SmoothResult(np.ascontiguousarray(out, dtype=np.float32), mode, meta, jitter)
