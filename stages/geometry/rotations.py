"""Rotation representations: axis-angle, quaternion, matrix, and 6D in three conventions.

Every function takes numpy arrays and returns numpy arrays of the same float dtype (float16, float32
or float64; integer or boolean input is promoted to float64), with any number of leading batch
dimensions: ``(..., 3)`` axis-angle, ``(..., 4)`` quaternion, ``(..., 3, 3)`` matrix, ``(..., 6)`` 6D.

Conventions used throughout:

* **Matrices** act on column vectors from the left (``x' = R @ x``), right-handed: a positive angle
  about +z maps +x to +y.
* **Axis-angle** is the rotation vector: unit axis times the angle in radians. Outputs have the
  angle in ``[0, pi]``; at exactly ``pi`` ``v`` and ``-v`` are the same rotation and either may come
  back.
* **Quaternions** are Hamilton quaternions in **(w, x, y, z)** order, real part first (kornia's
  order). Outputs are unit and canonicalised to ``w >= 0``; inputs need not be unit. Use
  :func:`quaternion_xyzw_to_wxyz` / :func:`quaternion_wxyz_to_xyzw` for scalar-last data (e.g. SciPy).
* **6D** arrays are never bare: they travel as :class:`Rot6D`, which tags the data with a
  :class:`SixDConvention` (research notes: ``models_dsag_umcvae.md`` section 1.5 and
  ``humanml3d_t2mgpt.md`` step 7).

Axis-angle and quaternion conversions go through kornia (``kornia.geometry.conversions``) on CPU
torch tensors. torch and kornia are imported lazily inside the functions, so importing this module
costs only numpy. Gram-Schmidt and the SVD projection are plain numpy.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

__all__ = [
    "SixDConvention", "Rot6D", "UntaggedSixDError", "require_rot6d", "rot6d_to_matrix",
    "matrix_to_rot6d", "axis_angle_to_matrix", "matrix_to_axis_angle", "quaternion_wxyz_to_matrix",
    "matrix_to_quaternion_wxyz", "axis_angle_to_quaternion_wxyz", "quaternion_wxyz_to_axis_angle",
    "quaternion_xyzw_to_wxyz", "quaternion_wxyz_to_xyzw", "orthonormalise",
]

# Floor on vector norms in Gram-Schmidt; only matters for degenerate 6D input (a zero first
# vector, or two parallel vectors), where no rotation is defined anyway. The references differ here:
# torch.nn.functional.normalize's default floor is 1e-12 (PyTorch3D), Zhou et al.'s code clamps at
# 1e-8, HumanML3D's cont6d_to_matrix has no floor.
_NORM_FLOOR = 1e-12


# --------------------------------------------------------------------------------------------------
# array plumbing
# --------------------------------------------------------------------------------------------------

def _as_float(x, name: str, tail: tuple[int, ...]) -> np.ndarray:
    """``x`` as a float16/32/64 array whose trailing shape is ``tail`` (ints/bools -> float64)."""
    a = np.asarray(x)
    if a.dtype.kind in "biu":
        a = a.astype(np.float64)
    elif a.dtype not in (np.float16, np.float32, np.float64):
        raise TypeError(f"{name}: expected a float16/32/64 array, got dtype {a.dtype}")
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        want = "(..., " + ", ".join(map(str, tail)) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def _kornia(fn_name: str, a: np.ndarray, **kwargs) -> np.ndarray:
    """Apply ``kornia.geometry.conversions.<fn_name>`` to ``a``; numpy out, ``a``'s dtype."""
    import torch  # lazy: importing this module must not import torch
    from kornia.geometry import conversions

    with torch.no_grad():
        out = getattr(conversions, fn_name)(torch.from_numpy(np.ascontiguousarray(a)), **kwargs)
    return out.numpy().astype(a.dtype, copy=False)


def _work_dtype(dtype: np.dtype) -> np.dtype:
    """numpy arithmetic is done in at least float32 (numpy's linalg has no float16)."""
    return np.promote_types(dtype, np.float32)


def _canonical_w(q: np.ndarray) -> np.ndarray:
    return np.where(q[..., :1] < 0, -q, q)


# --------------------------------------------------------------------------------------------------
# matrix <-> axis-angle <-> quaternion (kornia)
# --------------------------------------------------------------------------------------------------

def axis_angle_to_matrix(axis_angle) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (radians) -> rotation matrices ``(..., 3, 3)`` (Rodrigues)."""
    return _kornia("axis_angle_to_rotation_matrix", _as_float(axis_angle, "axis_angle", (3,)))


def matrix_to_axis_angle(R, check_rotation: bool = False) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> rotation vectors ``(..., 3)``, angle in ``[0, pi]``.

    The input is not projected onto SO(3): pass non-orthonormal matrices (e.g. smoothed ones)
    through :func:`orthonormalise` first. ``check_rotation=True`` makes kornia raise ``ValueError``
    for an input that is not a rotation (tolerance 100 eps of the dtype, and det > 0).
    """
    a = _as_float(R, "R", (3, 3))
    return _kornia("rotation_matrix_to_axis_angle", a, check_rotation=check_rotation)


def quaternion_wxyz_to_matrix(q_wxyz) -> np.ndarray:
    """Quaternions ``(..., 4)`` in (w, x, y, z) order (need not be unit) -> matrices ``(..., 3, 3)``.

    ``q`` and ``-q`` give the same matrix. The all-zero quaternion gives the identity (kornia).
    """
    return _kornia("quaternion_to_rotation_matrix", _as_float(q_wxyz, "q_wxyz", (4,)))


def matrix_to_quaternion_wxyz(R, check_rotation: bool = False) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)``, (w, x, y, z), ``w >= 0``."""
    a = _as_float(R, "R", (3, 3))
    return _canonical_w(_kornia("rotation_matrix_to_quaternion", a, check_rotation=check_rotation))


def axis_angle_to_quaternion_wxyz(axis_angle) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` -> unit quaternions ``(..., 4)``, (w, x, y, z), ``w >= 0``.

    For angles above ``pi`` kornia returns ``w < 0``; the sign is flipped (same rotation).
    """
    return _canonical_w(_kornia("axis_angle_to_quaternion", _as_float(axis_angle, "axis_angle", (3,))))


def quaternion_wxyz_to_axis_angle(q_wxyz) -> np.ndarray:
    """Quaternions ``(..., 4)`` in (w, x, y, z) order -> rotation vectors ``(..., 3)``, angle <= pi."""
    return _kornia("quaternion_to_axis_angle", _as_float(q_wxyz, "q_wxyz", (4,)))


def quaternion_xyzw_to_wxyz(q_xyzw) -> np.ndarray:
    """Reorder scalar-last quaternions (x, y, z, w) to scalar-first (w, x, y, z)."""
    q = _as_float(q_xyzw, "q_xyzw", (4,))
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quaternion_wxyz_to_xyzw(q_wxyz) -> np.ndarray:
    """Reorder scalar-first quaternions (w, x, y, z) to scalar-last (x, y, z, w)."""
    q = _as_float(q_wxyz, "q_wxyz", (4,))
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def orthonormalise(R) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to each ``(..., 3, 3)`` matrix, via SVD; det is always +1.

    With ``R = U S V^T``, the result is ``U diag(1, 1, d) V^T`` with ``d = det(U V^T)`` (= +-1), i.e.
    a reflection is turned into a rotation by flipping the direction of the smallest singular
    value. Use this before :func:`matrix_to_axis_angle` on matrices that are not exactly orthonormal.
    """
    a = _as_float(R, "R", (3, 3))
    U, _, Vt = np.linalg.svd(a.astype(_work_dtype(a.dtype)))
    d = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0).astype(U.dtype)
    U[..., :, 2] *= d[..., None]
    return (U @ Vt).astype(a.dtype, copy=False)


# --------------------------------------------------------------------------------------------------
# 6D
# --------------------------------------------------------------------------------------------------

class SixDConvention(enum.Enum):
    """Element order of a 6D rotation, in terms of the matrix entries ``R[i, j]`` (row i, column j).

    ``INTERLEAVED_COLUMNS`` (DSAG / MUGL ``rotmat_to_rot6d``): the first two **columns** kept as a
    3x2 block and flattened row-major::

        (R[0,0], R[0,1], R[1,0], R[1,1], R[2,0], R[2,1])      == R[..., :, :2].reshape(6)

    ``CONCATENATED_COLUMNS`` (Zhou et al. 2019; HumanML3D ``quaternion_to_cont6d``, also used by
    T2M-GPT's features): column 0, then column 1::

        (R[0,0], R[1,0], R[2,0], R[0,1], R[1,1], R[2,1])      == concat(R[..., :, 0], R[..., :, 1])

    ``ROWS`` (PyTorch3D ``matrix_to_rotation_6d``; ACTOR, UM-CVAE): the first two **rows**::

        (R[0,0], R[0,1], R[0,2], R[1,0], R[1,1], R[1,2])      == R[..., :2, :].reshape(6)

    ``ROWS`` of ``R`` equals ``CONCATENATED_COLUMNS`` of ``R^T``; the three are not interchangeable.
    Sources: shared notes ``models_dsag_umcvae.md`` section 1.5 and ``humanml3d_t2mgpt.md`` step 7;
    pytorch3d issue #1214 for the row/column mix-up.
    """

    INTERLEAVED_COLUMNS = "interleaved_columns"
    CONCATENATED_COLUMNS = "concatenated_columns"
    ROWS = "rows"


class UntaggedSixDError(TypeError):
    """A 6D array was given without its :class:`SixDConvention`."""


def _untagged_message(what: str) -> str:
    return (f"{what}: 6D rotations must be tagged with their convention; wrap the array as "
            "Rot6D(data, SixDConvention.INTERLEAVED_COLUMNS | CONCATENATED_COLUMNS | ROWS) "
            "(DSAG: interleaved columns; Zhou / HumanML3D: concatenated columns; "
            "PyTorch3D / ACTOR / UM-CVAE: rows)")


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _NORM_FLOOR)


def _gram_schmidt(a1: np.ndarray, a2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b1 = a1/|a1|, b2 = unit(a2 - (b1.a2) b1), b3 = b1 x b2 (DSAG and PyTorch3D)."""
    b1 = _normalise(a1)
    b2 = _normalise(a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1)
    return b1, b2, np.cross(b1, b2)


def _zhou_cross(a1: np.ndarray, a2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x = a1/|a1|, z = unit(x x a2), y = z x x (Zhou et al.'s and HumanML3D's reconstruction).

    Equal to :func:`_gram_schmidt` in exact arithmetic ((x x a2) x x = a2 - (x.a2) x for unit x);
    kept separate so that each convention is rebuilt the way its reference code does it.
    """
    x = _normalise(a1)
    z = _normalise(np.cross(x, a2))
    return x, np.cross(z, x), z


@dataclass(frozen=True, eq=False, repr=False)
class Rot6D:
    """A ``(..., 6)`` 6D rotation array tagged with its :class:`SixDConvention`.

    ``data`` is stored as a read-only view (not a copy) of the given array, promoted to float if it
    was integer. Reconstruction (:meth:`to_matrix`) follows each convention's reference:

    * ``INTERLEAVED_COLUMNS``: view as (3, 2); a1 = column 0 = (d0, d2, d4), a2 = column 1 =
      (d1, d3, d5); Gram-Schmidt b1 = a1/|a1|, b2 = unit(a2 - (b1.a2) b1), b3 = b1 x b2;
      ``R = [b1 b2 b3]`` as **columns**.
    * ``CONCATENATED_COLUMNS``: a1 = d[0:3] (column 0), a2 = d[3:6] (column 1); x = a1/|a1|,
      z = unit(x x a2), y = z x x; ``R = [x y z]`` as **columns** (Gram-Schmidt by cross products).
    * ``ROWS``: a1 = d[0:3] (row 0), a2 = d[3:6] (row 1); Gram-Schmidt as above;
      ``R = [b1; b2; b3]`` stacked as **rows**.

    In all three the first vector keeps its direction and the second is orthogonalised against it.
    The result is always a proper rotation (det +1), unless the input is degenerate (a1 = 0 or
    a2 parallel to a1).
    """

    data: np.ndarray
    convention: SixDConvention

    def __post_init__(self):
        if not isinstance(self.convention, SixDConvention):
            raise UntaggedSixDError(_untagged_message(
                f"Rot6D: convention must be a SixDConvention, got {self.convention!r}"))
        view = _as_float(self.data, "Rot6D.data", (6,)).view()
        view.flags.writeable = False
        object.__setattr__(self, "data", view)

    def __repr__(self) -> str:
        return f"Rot6D(shape={self.data.shape}, dtype={self.data.dtype}, convention={self.convention.name})"

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.data.shape[:-1]

    @property
    def dtype(self) -> np.dtype:
        return self.data.dtype

    # -- matrices -----------------------------------------------------------------------------
    @classmethod
    def from_matrix(cls, R, convention: SixDConvention) -> "Rot6D":
        """The 6D of ``R`` ``(..., 3, 3)`` in ``convention`` (a slice; ``R`` is not checked)."""
        if not isinstance(convention, SixDConvention):
            raise UntaggedSixDError(_untagged_message(f"Rot6D.from_matrix: got convention {convention!r}"))
        a = _as_float(R, "R", (3, 3))
        batch = a.shape[:-2]
        if convention is SixDConvention.INTERLEAVED_COLUMNS:
            d = a[..., :, :2].reshape(*batch, 6)
        elif convention is SixDConvention.CONCATENATED_COLUMNS:
            d = np.concatenate([a[..., :, 0], a[..., :, 1]], axis=-1)
        else:
            d = a[..., :2, :].reshape(*batch, 6)
        return cls(np.ascontiguousarray(d), convention)

    def to_matrix(self) -> np.ndarray:
        """Rotation matrices ``(..., 3, 3)``, rebuilt as the convention's reference does it."""
        d = self.data.astype(_work_dtype(self.dtype))
        conv = self.convention
        if conv is SixDConvention.INTERLEAVED_COLUMNS:
            block = d.reshape(*self.batch_shape, 3, 2)
            R = np.stack(_gram_schmidt(block[..., :, 0], block[..., :, 1]), axis=-1)
        elif conv is SixDConvention.CONCATENATED_COLUMNS:
            R = np.stack(_zhou_cross(d[..., :3], d[..., 3:]), axis=-1)
        else:
            R = np.stack(_gram_schmidt(d[..., :3], d[..., 3:]), axis=-2)
        return R.astype(self.dtype, copy=False)

    def convert(self, to_convention: SixDConvention) -> "Rot6D":
        """The same rotation in another convention, via the matrix: ``from_matrix(to_matrix())``.

        The result is the 6D of a proper rotation even when ``self`` is not orthonormal (it is
        projected by the reconstruction). Converting to the own convention returns ``self``.
        """
        if not isinstance(to_convention, SixDConvention):
            raise UntaggedSixDError(_untagged_message(f"Rot6D.convert: got convention {to_convention!r}"))
        if to_convention is self.convention:
            return self
        return Rot6D.from_matrix(self.to_matrix(), to_convention)

    # -- other representations ------------------------------------------------------------------
    @classmethod
    def from_axis_angle(cls, axis_angle, convention: SixDConvention) -> "Rot6D":
        return cls.from_matrix(axis_angle_to_matrix(axis_angle), convention)

    @classmethod
    def from_quaternion_wxyz(cls, q_wxyz, convention: SixDConvention) -> "Rot6D":
        return cls.from_matrix(quaternion_wxyz_to_matrix(q_wxyz), convention)

    def to_axis_angle(self) -> np.ndarray:
        return matrix_to_axis_angle(self.to_matrix())

    def to_quaternion_wxyz(self) -> np.ndarray:
        return matrix_to_quaternion_wxyz(self.to_matrix())


def require_rot6d(x, convention: SixDConvention | None = None) -> Rot6D:
    """Return ``x`` if it is a :class:`Rot6D` (in ``convention``, when given); refuse anything else.

    Use at model boundaries: a bare ``(..., 6)`` array raises :class:`UntaggedSixDError`, a
    ``Rot6D`` in another convention raises ``ValueError`` (call ``x.convert(convention)``).
    """
    if not isinstance(x, Rot6D):
        raise UntaggedSixDError(_untagged_message(f"got an untagged {type(x).__name__}"))
    if convention is not None:
        if not isinstance(convention, SixDConvention):
            raise UntaggedSixDError(_untagged_message(f"require_rot6d: got convention {convention!r}"))
        if x.convention is not convention:
            raise ValueError(f"6D rotation is in {x.convention.name}, {convention.name} is required; "
                             f"use x.convert(SixDConvention.{convention.name})")
    return x


def rot6d_to_matrix(x: Rot6D) -> np.ndarray:
    """Matrices of a tagged 6D rotation; a bare array raises :class:`UntaggedSixDError`."""
    return require_rot6d(x).to_matrix()


def matrix_to_rot6d(R, convention: SixDConvention) -> Rot6D:
    """Tagged 6D of matrices ``(..., 3, 3)``; same as :meth:`Rot6D.from_matrix`."""
    return Rot6D.from_matrix(R, convention)
