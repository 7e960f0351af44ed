"""Tests for stages.geometry.rotations: round trips, 6D conventions, Gram-Schmidt, shapes, dtypes, lazy torch."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from stages.geometry.rotations import (
    Rot6D,
    SixDConvention,
    UntaggedSixDError,
    axis_angle_to_matrix,
    axis_angle_to_quaternion_wxyz,
    matrix_to_axis_angle,
    matrix_to_quaternion_wxyz,
    matrix_to_rot6d,
    orthonormalise,
    quaternion_wxyz_to_axis_angle,
    quaternion_wxyz_to_matrix,
    quaternion_wxyz_to_xyzw,
    quaternion_xyzw_to_wxyz,
    require_rot6d,
    rot6d_to_matrix,
)

REPO = Path(__file__).resolve().parent.parent
CONVENTIONS = list(SixDConvention)
DTYPES = [np.float32, np.float64]
TOL = {np.float32: 2e-5, np.float64: 1e-12}

# Hand-made rotation: the Hamilton quaternion (w, x, y, z) = (1, -6, -5, 4) / sqrt(78) put into
# R = [[w2+x2-y2-z2, 2(xy-wz), 2(xz+wy)], [2(xy+wz), w2-x2+y2-z2, 2(yz-wx)], [2(xz-wy), 2(yz+wx), w2-x2-y2+z2]]
# gives 78 R = [[-4, 52, -58], [68, -26, -28], [-38, -52, -44]], i.e. 39 R as below. All nine entries
# are different and R is not symmetric, so any swap of entries shows.
R_HAND = np.array([[-2, 26, -29],
                   [34, -13, -14],
                   [-19, -26, -22]], dtype=np.float64) / 39.0
Q_HAND = np.array([1, -6, -5, 4], dtype=np.float64) / np.sqrt(78.0)
# The three layouts of R_HAND, written out by hand from the definitions (times 39):
SIXD_HAND = {
    # (r00, r01, r10, r11, r20, r21)
    SixDConvention.INTERLEAVED_COLUMNS: np.array([-2, 26, 34, -13, -19, -26]) / 39.0,
    # (r00, r10, r20, r01, r11, r21)
    SixDConvention.CONCATENATED_COLUMNS: np.array([-2, 34, -19, 26, -13, -26]) / 39.0,
    # (r00, r01, r02, r10, r11, r12)
    SixDConvention.ROWS: np.array([-2, 26, -29, 34, -13, -14]) / 39.0,
}


# --------------------------------------------------------------------------------------------------
# independent samplers and checks (numpy only, not the module under test)
# --------------------------------------------------------------------------------------------------

def random_matrices(rng, n: int) -> np.ndarray:
    """Haar-random rotations from the QR of Gaussian matrices (sign- and det-fixed)."""
    Q, Rr = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    Q = Q * np.sign(np.diagonal(Rr, axis1=-2, axis2=-1))[:, None, :]
    Q[np.linalg.det(Q) < 0, :, 0] *= -1
    return Q


def random_unit_axes(rng, n: int) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=-1, keepdims=True)


def random_axis_angles(rng, n: int) -> np.ndarray:
    """Angles in [0, pi - 1e-3]: strictly below pi, where the rotation vector is unique."""
    return random_unit_axes(rng, n) * rng.uniform(0, np.pi - 1e-3, size=(n, 1))


def random_quaternions(rng, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q[np.abs(q[:, 0]) > 1e-3]  # keep away from w = 0, where the canonical sign is ambiguous


def rodrigues(v: np.ndarray) -> np.ndarray:
    """Reference R = I + sin(t) K + (1 - cos(t)) K^2 for one rotation vector, t = |v|, K = [u]x."""
    t = np.linalg.norm(v)
    if t == 0:
        return np.eye(3)
    x, y, z = v / t
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def assert_proper_rotation(R: np.ndarray, tol: float) -> None:
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=tol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=tol)


def assert_same_quaternion(q1, q2, tol):
    """Equal up to the sign of the double cover."""
    dist = np.minimum(np.abs(q1 - q2).max(-1), np.abs(q1 + q2).max(-1))
    assert dist.max() <= tol, dist.max()


# --------------------------------------------------------------------------------------------------
# round trips between every pair of representations
# --------------------------------------------------------------------------------------------------

REPS = ["axis_angle", "quaternion_wxyz", "matrix"] + [f"6d_{c.value}" for c in CONVENTIONS]


def _conv(rep: str) -> SixDConvention:
    return SixDConvention(rep[3:])


def sample(rep: str, rng, n: int, dtype):
    if rep == "axis_angle":
        return random_axis_angles(rng, n).astype(dtype)
    if rep == "quaternion_wxyz":
        return random_quaternions(rng, n).astype(dtype)
    R = random_matrices(rng, n).astype(dtype)
    if rep == "matrix":
        return R
    slices = {  # the layouts, indexed by hand
        SixDConvention.INTERLEAVED_COLUMNS: [R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 0], R[:, 2, 1]],
        SixDConvention.CONCATENATED_COLUMNS: [R[:, 0, 0], R[:, 1, 0], R[:, 2, 0], R[:, 0, 1], R[:, 1, 1], R[:, 2, 1]],
        SixDConvention.ROWS: [R[:, 0, 0], R[:, 0, 1], R[:, 0, 2], R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]],
    }
    return Rot6D(np.stack(slices[_conv(rep)], axis=-1), _conv(rep))


def convert(x, src: str, dst: str):
    """Convert with the most direct public function for each pair."""
    if src == dst:
        return x
    direct = {
        ("axis_angle", "matrix"): axis_angle_to_matrix,
        ("matrix", "axis_angle"): matrix_to_axis_angle,
        ("quaternion_wxyz", "matrix"): quaternion_wxyz_to_matrix,
        ("matrix", "quaternion_wxyz"): matrix_to_quaternion_wxyz,
        ("axis_angle", "quaternion_wxyz"): axis_angle_to_quaternion_wxyz,
        ("quaternion_wxyz", "axis_angle"): quaternion_wxyz_to_axis_angle,
    }
    if (src, dst) in direct:
        return direct[(src, dst)](x)
    if src.startswith("6d") and dst.startswith("6d"):
        return x.convert(_conv(dst))
    if dst.startswith("6d"):
        maker = {"axis_angle": Rot6D.from_axis_angle, "quaternion_wxyz": Rot6D.from_quaternion_wxyz,
                 "matrix": Rot6D.from_matrix}[src]
        return maker(x, _conv(dst))
    return {"axis_angle": x.to_axis_angle, "quaternion_wxyz": x.to_quaternion_wxyz,
            "matrix": x.to_matrix}[dst]()


def assert_same(rep: str, a, b, tol):
    if rep == "quaternion_wxyz":
        assert_same_quaternion(a, b, tol)
    elif rep.startswith("6d"):
        assert a.convention is b.convention
        np.testing.assert_allclose(a.data, b.data, atol=tol)
    else:
        np.testing.assert_allclose(a, b, atol=tol)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("src,dst", [p for p in itertools.permutations(REPS, 2)])
def test_round_trip_every_pair(src, dst, dtype):
    rng = np.random.default_rng(zlib.crc32(f"{src}->{dst}".encode()))  # stable across processes
    x = sample(src, rng, 500, dtype)
    y = convert(x, src, dst)
    back = convert(y, dst, src)
    assert_same(src, x, back, TOL[dtype])
    # and the intermediate represents the same rotation as the input
    np.testing.assert_allclose(convert(y, dst, "matrix"), convert(x, src, "matrix"), atol=TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 1e-6, 1e-4, 1e-2])
def test_axis_angle_near_identity(angle, dtype):
    rng = np.random.default_rng(1)
    aa = (random_unit_axes(rng, 200) * angle).astype(dtype)
    R = axis_angle_to_matrix(aa)
    assert_proper_rotation(R, TOL[dtype])
    np.testing.assert_allclose(matrix_to_axis_angle(R), aa, rtol=1e-5 if dtype == np.float32 else 1e-10,
                               atol=1e-30)
    np.testing.assert_allclose(quaternion_wxyz_to_axis_angle(axis_angle_to_quaternion_wxyz(aa)), aa,
                               rtol=1e-5 if dtype == np.float32 else 1e-10, atol=1e-30)


@pytest.mark.parametrize("dtype,eps", [(np.float32, 1e-2), (np.float32, 1e-4), (np.float32, 1e-5),
                                       (np.float64, 1e-2), (np.float64, 1e-5), (np.float64, 1e-7),
                                       (np.float64, 1e-9)])
def test_axis_angle_near_180(dtype, eps):
    """Below pi the rotation vector is unique and must come back as it was, sign of the axis included."""
    rng = np.random.default_rng(2)
    aa = (random_unit_axes(rng, 200) * (np.pi - eps)).astype(dtype)
    R = axis_angle_to_matrix(aa)
    assert_proper_rotation(R, TOL[dtype])
    tol = 1e-5 if dtype == np.float32 else 1e-9
    np.testing.assert_allclose(matrix_to_axis_angle(R), aa, atol=tol)
    np.testing.assert_allclose(quaternion_wxyz_to_axis_angle(axis_angle_to_quaternion_wxyz(aa)), aa, atol=tol)
    for conv in CONVENTIONS:
        np.testing.assert_allclose(Rot6D.from_axis_angle(aa, conv).to_axis_angle(), aa, atol=tol)


@pytest.mark.parametrize("dtype", DTYPES)
def test_axis_angle_exactly_180(dtype):
    """At pi, v and -v are the same rotation: either may come back, and the matrix is the same."""
    rng = np.random.default_rng(3)
    aa = (random_unit_axes(rng, 200) * np.pi).astype(dtype)
    R = axis_angle_to_matrix(aa)
    back = matrix_to_axis_angle(R)
    dist = np.minimum(np.abs(back - aa).max(-1), np.abs(back + aa).max(-1))
    assert dist.max() <= (1e-5 if dtype == np.float32 else 1e-9)
    np.testing.assert_allclose(axis_angle_to_matrix(back), R, atol=TOL[dtype])


def test_axis_angle_matches_rodrigues():
    rng = np.random.default_rng(4)
    aa = np.concatenate([random_axis_angles(rng, 50), random_unit_axes(rng, 5) * np.pi, np.zeros((1, 3))])
    R = axis_angle_to_matrix(aa)
    for v, M in zip(aa, R):
        np.testing.assert_allclose(M, rodrigues(v), atol=1e-12)


def test_quaternions_are_unit_with_non_negative_w():
    """kornia's matrix->quaternion may return w < 0 when trace(R) <= 0; ours is canonical."""
    rng = np.random.default_rng(12)
    aa = random_unit_axes(rng, 500) * rng.uniform(2.5, np.pi, size=(500, 1))  # trace(R) < 0 for all
    for q in (matrix_to_quaternion_wxyz(axis_angle_to_matrix(aa)), axis_angle_to_quaternion_wxyz(aa)):
        assert (q[:, 0] >= 0).all()
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_long_rotation_vectors_wrap_and_canonical_quaternion():
    aa = np.array([[0.0, 0.0, 4.0], [2 * np.pi, 0.0, 0.0]])
    q = axis_angle_to_quaternion_wxyz(aa)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(quaternion_wxyz_to_matrix(q), axis_angle_to_matrix(aa), atol=1e-12)
    back = matrix_to_axis_angle(axis_angle_to_matrix(aa))
    np.testing.assert_allclose(back[0], [0.0, 0.0, 4.0 - 2 * np.pi], atol=1e-12)  # angle <= pi
    np.testing.assert_allclose(back[1], 0.0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# conventions on hand-made rotations
# --------------------------------------------------------------------------------------------------

def test_hand_rotation_is_a_rotation():
    assert_proper_rotation(R_HAND, 1e-15)


def test_quarter_turn_about_z_pins_handedness_and_quaternion_order():
    aa = np.array([0.0, 0.0, np.pi / 2])
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # maps +x to +y
    np.testing.assert_allclose(axis_angle_to_matrix(aa), Rz, atol=1e-15)
    q = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # (w, x, y, z)
    np.testing.assert_allclose(axis_angle_to_quaternion_wxyz(aa), q, atol=1e-15)
    np.testing.assert_allclose(matrix_to_quaternion_wxyz(Rz), q, atol=1e-15)
    np.testing.assert_allclose(quaternion_wxyz_to_matrix(q), Rz, atol=1e-15)
    np.testing.assert_allclose(quaternion_wxyz_to_xyzw(q), [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])


def test_hand_rotation_quaternion_and_axis_angle():
    np.testing.assert_allclose(matrix_to_quaternion_wxyz(R_HAND), Q_HAND, atol=1e-15)
    np.testing.assert_allclose(quaternion_wxyz_to_matrix(Q_HAND), R_HAND, atol=1e-15)
    np.testing.assert_allclose(quaternion_wxyz_to_matrix(3.0 * Q_HAND), R_HAND, atol=1e-15)  # non-unit ok
    # angle = 2 acos(w), axis = (x, y, z) / |(x, y, z)|
    aa = 2 * np.arccos(1 / np.sqrt(78)) * np.array([-6.0, -5.0, 4.0]) / np.sqrt(77)
    np.testing.assert_allclose(matrix_to_axis_angle(R_HAND), aa, atol=1e-14)
    np.testing.assert_allclose(axis_angle_to_matrix(aa), R_HAND, atol=1e-14)


@pytest.mark.parametrize("conv", CONVENTIONS)
def test_hand_rotation_six_numbers(conv):
    x = Rot6D.from_matrix(R_HAND, conv)
    np.testing.assert_array_equal(x.data, SIXD_HAND[conv])
    np.testing.assert_allclose(x.to_matrix(), R_HAND, atol=1e-15)


def test_hand_rotation_layouts_differ():
    for a, b in itertools.combinations(CONVENTIONS, 2):
        assert not np.allclose(SIXD_HAND[a], SIXD_HAND[b]), (a, b)
        # reading one layout as another gives a different rotation
        assert not np.allclose(Rot6D(SIXD_HAND[a], b).to_matrix(), R_HAND)


def test_rows_equal_concatenated_columns_of_transpose():
    np.testing.assert_array_equal(Rot6D.from_matrix(R_HAND, SixDConvention.ROWS).data,
                                  Rot6D.from_matrix(R_HAND.T, SixDConvention.CONCATENATED_COLUMNS).data)


# --------------------------------------------------------------------------------------------------
# 6D: conversions between conventions, Gram-Schmidt
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("src,dst", list(itertools.product(CONVENTIONS, CONVENTIONS)))
def test_convert_equals_through_matrix(src, dst, dtype):
    rng = np.random.default_rng(5)
    R = random_matrices(rng, 300).astype(dtype)
    x = Rot6D.from_matrix(R, src)
    y = x.convert(dst)
    assert y.convention is dst and y.dtype == dtype
    np.testing.assert_allclose(y.data, Rot6D.from_matrix(R, dst).data, atol=TOL[dtype])
    # on a perturbed (non-orthonormal) 6D it is by definition from_matrix(to_matrix())
    noisy = Rot6D(x.data + rng.normal(scale=0.2, size=x.data.shape).astype(dtype), src)
    if src is not dst:
        np.testing.assert_array_equal(noisy.convert(dst).data, Rot6D.from_matrix(noisy.to_matrix(), dst).data)
    np.testing.assert_allclose(noisy.convert(dst).to_matrix(), noisy.to_matrix(), atol=TOL[dtype])


def test_convert_to_own_convention_is_identity():
    x = Rot6D(np.arange(6.0) + 1, SixDConvention.ROWS)
    assert x.convert(SixDConvention.ROWS) is x


def _first_two(conv: SixDConvention, d: np.ndarray):
    if conv is SixDConvention.INTERLEAVED_COLUMNS:
        return d[..., 0::2], d[..., 1::2]
    return d[..., :3], d[..., 3:]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("conv", CONVENTIONS)
def test_gram_schmidt_of_perturbed_6d(conv, dtype):
    rng = np.random.default_rng(6)
    R0 = random_matrices(rng, 400)
    d = Rot6D.from_matrix(R0, conv).data
    d = (d * rng.uniform(0.5, 2.0, size=(400, 1)) + rng.normal(scale=0.3, size=d.shape)).astype(dtype)
    R = Rot6D(d, conv).to_matrix()
    assert R.dtype == dtype
    assert_proper_rotation(R, 1e-5 if dtype == np.float32 else 1e-12)
    # which vectors are used, in which order: the first keeps its direction, the second is
    # orthogonalised against it, and they land in columns (column conventions) or rows (ROWS)
    a1, a2 = (v.astype(np.float64) for v in _first_two(conv, d))
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    b2 = a2 - np.sum(b1 * a2, -1, keepdims=True) * b1
    b2 /= np.linalg.norm(b2, axis=-1, keepdims=True)
    got1, got2 = (R[..., :, 0], R[..., :, 1]) if conv is not SixDConvention.ROWS else (R[..., 0, :], R[..., 1, :])
    tol = 1e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(got1, b1, atol=tol)
    np.testing.assert_allclose(got2, b2, atol=tol)


@pytest.mark.parametrize("conv", CONVENTIONS)
def test_6d_of_rotation_is_fixed_point(conv):
    rng = np.random.default_rng(7)
    x = Rot6D.from_matrix(random_matrices(rng, 100), conv)
    np.testing.assert_allclose(Rot6D.from_matrix(x.to_matrix(), conv).data, x.data, atol=1e-14)


# --------------------------------------------------------------------------------------------------
# tagging
# --------------------------------------------------------------------------------------------------

def test_untagged_6d_refused():
    d = np.zeros((5, 6))
    with pytest.raises(UntaggedSixDError, match="tagged"):
        rot6d_to_matrix(d)
    with pytest.raises(UntaggedSixDError):
        require_rot6d(d, SixDConvention.ROWS)
    for bad in (None, "rows", 0):
        with pytest.raises(UntaggedSixDError):
            Rot6D(d, bad)
        with pytest.raises(UntaggedSixDError):
            matrix_to_rot6d(np.eye(3), bad)
        with pytest.raises(UntaggedSixDError):
            Rot6D(d, SixDConvention.ROWS).convert(bad)
    assert issubclass(UntaggedSixDError, TypeError)


def test_require_rot6d_checks_convention():
    x = Rot6D(np.tile([1.0, 0, 0, 0, 1, 0], (4, 1)), SixDConvention.ROWS)
    assert require_rot6d(x) is x
    assert require_rot6d(x, SixDConvention.ROWS) is x
    with pytest.raises(ValueError, match="convert"):
        require_rot6d(x, SixDConvention.INTERLEAVED_COLUMNS)
    np.testing.assert_allclose(rot6d_to_matrix(x), np.broadcast_to(np.eye(3), (4, 3, 3)))


def test_rot6d_frozen_and_read_only():
    src = np.arange(12.0).reshape(2, 6)
    x = Rot6D(src, SixDConvention.CONCATENATED_COLUMNS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.convention = SixDConvention.ROWS
    with pytest.raises(ValueError):
        x.data[0, 0] = 1.0
    src[0, 0] = 5.0  # the caller's array stays writable (a view is stored, not a copy)
    assert "CONCATENATED_COLUMNS" in repr(x)


@pytest.mark.parametrize("shape", [(5,), (2, 3, 7), (2, 3, 4, 5)])
def test_wrong_shapes_rejected(shape):
    with pytest.raises(ValueError):
        Rot6D(np.zeros(shape), SixDConvention.ROWS)
    with pytest.raises(ValueError):
        axis_angle_to_matrix(np.zeros(shape))
    with pytest.raises(ValueError):
        orthonormalise(np.zeros(shape))


# --------------------------------------------------------------------------------------------------
# orthonormalise
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", DTYPES)
def test_orthonormalise(dtype):
    rng = np.random.default_rng(8)
    R = random_matrices(rng, 200)
    tol = 1e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(orthonormalise(R.astype(dtype)), R, atol=tol)  # rotations are fixed
    # M = R S with S symmetric positive definite: the nearest rotation is R (polar decomposition)
    A = rng.normal(scale=0.3, size=(200, 3, 3))
    S = np.eye(3) + A @ np.swapaxes(A, -1, -2)
    out = orthonormalise((R @ S).astype(dtype))
    assert out.dtype == dtype
    np.testing.assert_allclose(out, R, atol=10 * tol)
    # arbitrary matrices, reflections included, give proper rotations
    M = rng.normal(size=(200, 3, 3)).astype(dtype)
    assert (np.linalg.det(M) < 0).any()
    assert_proper_rotation(orthonormalise(M), tol)
    np.testing.assert_allclose(orthonormalise(np.diag([1.0, 2.0, -3.0]).astype(dtype)),
                               np.diag([-1.0, 1.0, -1.0]), atol=tol)  # flips the smallest |s| (x)


# --------------------------------------------------------------------------------------------------
# shapes and dtypes
# --------------------------------------------------------------------------------------------------

SHAPE_CASES = [
    # name, function, input trailing shape, output trailing shape
    ("axis_angle_to_matrix", axis_angle_to_matrix, (3,), (3, 3)),
    ("matrix_to_axis_angle", matrix_to_axis_angle, (3, 3), (3,)),
    ("quaternion_wxyz_to_matrix", quaternion_wxyz_to_matrix, (4,), (3, 3)),
    ("matrix_to_quaternion_wxyz", matrix_to_quaternion_wxyz, (3, 3), (4,)),
    ("axis_angle_to_quaternion_wxyz", axis_angle_to_quaternion_wxyz, (3,), (4,)),
    ("quaternion_wxyz_to_axis_angle", quaternion_wxyz_to_axis_angle, (4,), (3,)),
    ("quaternion_xyzw_to_wxyz", quaternion_xyzw_to_wxyz, (4,), (4,)),
    ("quaternion_wxyz_to_xyzw", quaternion_wxyz_to_xyzw, (4,), (4,)),
    ("orthonormalise", orthonormalise, (3, 3), (3, 3)),
] + [
    (f"to_matrix_{c.value}", (lambda c: lambda d: Rot6D(d, c).to_matrix())(c), (6,), (3, 3)) for c in CONVENTIONS
] + [
    (f"from_matrix_{c.value}", (lambda c: lambda R: Rot6D.from_matrix(R, c).data)(c), (3, 3), (6,)) for c in CONVENTIONS
] + [
    (f"convert_{a.value}_{b.value}", (lambda a, b: lambda d: Rot6D(d, a).convert(b).data)(a, b), (6,), (6,))
    for a, b in itertools.permutations(CONVENTIONS, 2)
]


def _valid_input(tail, batch, dtype, rng):
    n = int(np.prod(batch))
    if tail == (3, 3):
        x = random_matrices(rng, n)
    elif tail == (3,):
        x = random_axis_angles(rng, n)
    elif tail == (4,):
        x = rng.normal(size=(n, 4))
    else:
        x = Rot6D.from_matrix(random_matrices(rng, n), SixDConvention.ROWS).data
    return x.reshape(*batch, *tail).astype(dtype)


@pytest.mark.parametrize("batch", [(), (7,), (2, 5, 4), (2, 3, 4, 5), (0,), (3, 0, 2)])
@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
@pytest.mark.parametrize("name,fn,tail_in,tail_out", SHAPE_CASES, ids=[c[0] for c in SHAPE_CASES])
def test_shape_and_dtype_preserved(name, fn, tail_in, tail_out, dtype, batch):
    rng = np.random.default_rng(9)
    x = _valid_input(tail_in, batch, dtype, rng)
    y = fn(x)
    assert isinstance(y, np.ndarray)
    assert y.shape == (*batch, *tail_out)
    assert y.dtype == dtype


def test_batched_equals_elementwise():
    """(B, T, J, ...) batches give the same numbers as one rotation at a time."""
    rng = np.random.default_rng(10)
    aa = random_axis_angles(rng, 2 * 3 * 4).reshape(2, 3, 4, 3)
    R = axis_angle_to_matrix(aa)
    for idx in np.ndindex(2, 3, 4):
        np.testing.assert_array_equal(R[idx], axis_angle_to_matrix(aa[idx]))
    for conv in CONVENTIONS:
        x = Rot6D.from_matrix(R, conv)
        assert x.batch_shape == (2, 3, 4)
        back = x.to_matrix()
        for idx in np.ndindex(2, 3, 4):
            np.testing.assert_allclose(back[idx], Rot6D.from_matrix(R[idx], conv).to_matrix(), atol=1e-15)


def test_non_contiguous_input():
    rng = np.random.default_rng(11)
    R = random_matrices(rng, 20)
    Rt = np.swapaxes(R, -1, -2)  # a strided view
    np.testing.assert_allclose(matrix_to_axis_angle(Rt), -matrix_to_axis_angle(R), atol=1e-12)


def test_integer_input_promoted_to_float64():
    assert axis_angle_to_matrix(np.array([0, 0, 1])).dtype == np.float64
    assert orthonormalise(np.eye(3, dtype=int)).dtype == np.float64
    assert Rot6D(np.array([1, 0, 0, 0, 1, 0]), SixDConvention.ROWS).dtype == np.float64
    with pytest.raises(TypeError):
        axis_angle_to_matrix(np.zeros(3, dtype=complex))


def test_xyzw_wxyz_round_trip():
    q = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    np.testing.assert_array_equal(quaternion_wxyz_to_xyzw(quaternion_xyzw_to_wxyz(q)), q)
    np.testing.assert_array_equal(quaternion_xyzw_to_wxyz(q)[..., 0], q[..., 3])


# --------------------------------------------------------------------------------------------------
# torch is imported lazily
# --------------------------------------------------------------------------------------------------

def test_import_does_not_import_torch():
    code = (
        "import sys\n"
        "import stages.geometry.rotations as r\n"
        "assert 'torch' not in sys.modules, 'torch imported at module import'\n"
        "assert 'kornia' not in sys.modules, 'kornia imported at module import'\n"
        "r.Rot6D.from_matrix(r.orthonormalise([[1., 0, 0], [0, 1, 0], [0, 0, 1]]), r.SixDConvention.ROWS).to_matrix()\n"
        "assert 'torch' not in sys.modules, 'numpy-only paths imported torch'\n"
        "r.axis_angle_to_matrix([0., 0., 1.])\n"
        "assert 'torch' in sys.modules and 'kornia' in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
