"""HumanML3D 263-d features: the reference oracle, the shipped sample, compat vs fixed, round trips,
invariants, short clips, batching and the layout (stages/features/hml263.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.skeletons import T2M_22
from stages.features import hml263 as H
from stages.features.hml263 import (FIX_SENSITIVE_DIMS, LAYOUT, Fixes, dims_changed_by,
                                    hml263_features, hml263_features_batch, recover_all_frames,
                                    recover_from_ric, recover_root_rot_pos)
from stages.readers.humanml3d import mirror_joints

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
ORACLE = SHARED / "oracle"
SAMPLES = SHARED / "samples" / "humanml3d"
CASES = ("walk_turn", "walk_turn_mirror")
# Oracle README tolerances, per dim group.
GROUP_ATOL = ((slice(0, 67), 1e-5), (slice(67, 193), 1e-4), (slice(193, 259), 1e-5), (slice(259, 263), 0.0))
UNCHANGED = np.setdiff1d(np.arange(263), FIX_SENSITIVE_DIMS)


def _need(*paths: Path) -> None:
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} is absent (../shared)")


def _oracle(name: str) -> np.ndarray:
    path = ORACLE / f"{name}.npy"
    _need(path)
    return np.load(path, allow_pickle=False)


def _assert_groups_close(ours: np.ndarray, ref: np.ndarray, scale: float = 1.0) -> None:
    for dims, atol in GROUP_ATOL:
        np.testing.assert_allclose(ours[:, dims], ref[:, dims], rtol=0, atol=atol * scale,
                                   err_msg=f"dims {dims.start}:{dims.stop}")


# --- generated motion: our own little rig on the t2m skeleton ----------------------------------

def _rotations(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: (..., 3) axis-angle -> (..., 3, 3)."""
    angle = np.linalg.norm(axis_angle, axis=-1)[..., None, None]
    k = axis_angle / np.maximum(angle[..., 0], 1e-12)
    K = np.zeros(axis_angle.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def walk(frames: int = 120, turn: float = 0.35, speed: float = 1.1, heading: float = 0.6,
         seed: int = 0, scale: float = 1.06) -> np.ndarray:
    """A turning walk (T, 22, 3) in the joints/ frame: swinging legs and arms, a torso twist
    against the pelvis (so the hip term of the facing vector matters), noise, bones ``scale``
    times the target lengths with a little per-bone jitter, the floor off y = 0."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 20.0
    phase = 2 * np.pi * 0.9 * t
    local = rng.normal(scale=0.03, size=(frames, 22, 3))
    local[:, 1, 0] -= 0.4 * np.sin(phase)
    local[:, 2, 0] += 0.4 * np.sin(phase)
    local[:, 4, 0] += 0.7 * np.clip(np.sin(phase + np.pi / 2), 0, None)
    local[:, 5, 0] += 0.7 * np.clip(np.sin(phase - np.pi / 2), 0, None)
    local[:, 16, 0] += 0.3 * np.sin(phase)
    local[:, 17, 0] -= 0.3 * np.sin(phase)
    local[:, 18, 0] -= 0.3
    local[:, 19, 0] -= 0.3
    local[:, 3, 1] += 0.25 * np.sin(phase)  # torso twist
    yaw = heading + turn * t
    local[:, 0] = 0.0
    local[:, 0, 0], local[:, 0, 2] = 0.06 * np.sin(phase), 0.04 * np.cos(phase)  # pelvis tilt
    offsets = (np.array(H.RAW_OFFSETS, float) * np.array(H.TARGET_BONE_LENGTHS)[:, None]
               * scale * rng.uniform(0.97, 1.03, size=(22, 1)))
    root = np.zeros((frames, 3))
    step = speed / 20.0 * np.stack([np.sin(yaw), np.zeros(frames), np.cos(yaw)], axis=-1)
    root[1:] = np.cumsum(step[:-1], axis=0)
    root += (1.5, 0.9 * scale, -0.7)
    root[:, 1] += 0.02 * np.abs(np.sin(phase))
    rot = _rotations(local)
    rot[:, 0] = _rotations(np.stack([0 * yaw, yaw, 0 * yaw], axis=-1)) @ rot[:, 0]
    glob = np.empty_like(rot)
    pos = np.empty((frames, 22, 3))
    glob[:, 0], pos[:, 0] = rot[:, 0], root
    for j in range(1, 22):
        p = H.PARENTS[j]
        glob[:, j] = glob[:, p] @ rot[:, j]
        pos[:, j] = pos[:, p] + glob[:, p] @ offsets[j]
    return pos


def rest_clip(frames: int, root_z: np.ndarray | None = None, yaw: np.ndarray | None = None) -> np.ndarray:
    """The target skeleton in its zero pose (every bone along its raw axis), root at height 1,
    moved along z by ``root_z`` and turned about the root by ``yaw`` per frame."""
    offsets = np.array(H.RAW_OFFSETS, float) * np.array(H.TARGET_BONE_LENGTHS)[:, None]
    rest = np.zeros((22, 3))
    for j in range(1, 22):
        rest[j] = rest[H.PARENTS[j]] + offsets[j]
    yaw = np.zeros(frames) if yaw is None else yaw
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    out = np.stack([c * rest[:, 0] + s * rest[:, 2], np.broadcast_to(rest[:, 1], (frames, 22)),
                    -s * rest[:, 0] + c * rest[:, 2]], axis=-1)
    out[..., 1] += 1.0
    if root_z is not None:
        out[..., 2] += root_z[:, None]
    return out


@pytest.fixture(scope="module")
def walking() -> np.ndarray:
    return walk()


@pytest.fixture(scope="module")
def crossing() -> np.ndarray:
    """Turns 0.6 rad/s for 8 s: the heading passes 180 degrees from the start once."""
    return walk(frames=160, turn=0.6, heading=-0.3, seed=3)


# --- constants -----------------------------------------------------------------------------------

def test_constants_match_skeleton_and_oracle():
    assert H.PARENTS == T2M_22.parents
    assert tuple(map(tuple, H.KINEMATIC_CHAIN)) == tuple(map(tuple, T2M_22.chains))
    assert np.array_equal(np.array(H.RAW_OFFSETS), np.array(T2M_22.raw_offsets))
    assert H.FEATURE_DIM == 263 and sum(s.stop - s.start for s in LAYOUT.values()) == 263
    tgt = _oracle("tgt_offsets")
    lengths = np.float32(H.TARGET_BONE_LENGTHS)
    assert np.array_equal(tgt, lengths[:, None] * np.array(H.RAW_OFFSETS, np.float32))


def test_dims_changed_by_each_fix():
    assert np.array_equal(dims_changed_by("fixed"), FIX_SENSITIVE_DIMS)
    assert len(FIX_SENSITIVE_DIMS) == 109 and dims_changed_by("compat").size == 0
    assert dims_changed_by(Fixes(arcsin_sign=True)).tolist() == [0]
    frame0 = set(dims_changed_by(Fixes(frame0_root=True)).tolist())
    assert frame0 == set(FIX_SENSITIVE_DIMS.tolist()) - {1, 2}
    kept = set(UNCHANGED.tolist())
    assert {3, 5, 259, 260, 261, 262, 194} <= kept  # root y, ric y of joint 1, contacts, vel y
    assert {68, 71} <= kept and {67, 69, 70, 72} <= set(FIX_SENSITIVE_DIMS.tolist())  # joint 1 6D
    assert set(range(85, 139)) <= kept  # 6D of joints 4..12 (not first links)
    with pytest.raises(ValueError, match="mode must be one of"):
        hml263_features(walk(5), mode="exact")


# --- oracle and the shipped sample ---------------------------------------------------------------

@pytest.mark.parametrize("case", CASES)
def test_oracle_every_array(case):
    joints = _oracle(f"input_{case}")
    features, inter = hml263_features(joints, return_intermediates=True)
    ref = _oracle(f"ref_{case}_features263")
    assert features.shape == ref.shape == (119, 263) and features.dtype == np.float32
    _assert_groups_close(features, ref)
    for name in ("retargeted", "global_positions", "ric_positions", "l_velocity"):
        np.testing.assert_allclose(inter[name], _oracle(f"ref_{case}_{name}"), rtol=0, atol=1e-5,
                                   err_msg=name)
    recovered = _oracle(f"ref_{case}_recovered_joints")
    np.testing.assert_allclose(recover_from_ric(ref), recovered, rtol=0, atol=1e-5)
    np.testing.assert_allclose(recover_from_ric(features), recovered, rtol=0, atol=1e-5)


def test_oracle_mirror_input():
    assert np.array_equal(mirror_joints(_oracle("input_walk_turn")), _oracle("input_walk_turn_mirror"))


def test_recover_reproduces_shipped_new_joints():
    _need(SAMPLES / "new_joint_vecs_012314.npy", SAMPLES / "new_joints_012314.npy")
    vecs = np.load(SAMPLES / "new_joint_vecs_012314.npy", allow_pickle=False)
    joints = np.load(SAMPLES / "new_joints_012314.npy", allow_pickle=False)
    ours = recover_from_ric(vecs)
    assert ours.shape == joints.shape == (170, 22, 3) and ours.dtype == np.float32
    np.testing.assert_allclose(ours, joints, rtol=0, atol=1e-6)
    assert np.array_equal(recover_from_ric(np.stack([vecs, vecs]))[1], ours)  # batched
    quat, root = recover_root_rot_pos(vecs)
    assert np.array_equal(root, ours[:, 0]) and quat.shape == (170, 4)
    # the shipped clip is already retargeted: its bones have the target lengths
    bones = np.linalg.norm(joints[:, 1:] - joints[:, list(H.PARENTS[1:])], axis=-1)
    np.testing.assert_allclose(bones, np.broadcast_to(H.TARGET_BONE_LENGTHS[1:], bones.shape), atol=3e-6)


def test_shipped_joints_reprocessed_give_shipped_features():
    """Real data: new_joints/012314 (170 frames, already retargeted) through compat mode gives the
    shipped new_joint_vecs/012314 (built from the 171-frame original) within the oracle tolerances
    on every row whose smoothing window (80 frames) cannot see the missing last frame; the tail
    differs only by that window. The clip twists its torso a lot, so quirk 1 is tested hard: the
    hip-order fix moves the RIC block by up to 0.5 m here."""
    _need(SAMPLES / "new_joint_vecs_012314.npy", SAMPLES / "new_joints_012314.npy")
    vecs = np.load(SAMPLES / "new_joint_vecs_012314.npy", allow_pickle=False)
    joints = np.load(SAMPLES / "new_joints_012314.npy", allow_pickle=False)
    ours = hml263_features(joints)
    assert ours.shape == (169, 263)
    _assert_groups_close(ours[:89], vecs[:89])
    assert np.array_equal(ours[:, 259:], vecs[:169, 259:])
    tail = np.abs(ours - vecs[:169])
    assert tail[:, :4].max() < 5e-4 and tail[:, 4:67].max() < 1e-2 and tail[:, 67:193].max() < 2e-2
    assert np.abs(hml263_features(joints, mode=Fixes(hip_order=True)) - ours)[:, 4:67].max() > 0.3


def test_oracle_compat_and_fixed_differ_only_in_documented_dims():
    joints = _oracle("input_walk_turn")
    compat, fixed = hml263_features(joints), hml263_features(joints, mode="fixed")
    assert np.array_equal(compat[:, UNCHANGED], fixed[:, UNCHANGED])
    moved = np.abs(compat - fixed).max(axis=0)
    assert moved[0] > 1e-2 and moved[1:3].max() > 1e-4 and moved[FIX_SENSITIVE_DIMS].min() > 0
    # no heading crossing in the oracle: the arcsin fix alone changes nothing
    assert np.array_equal(hml263_features(joints, mode=Fixes(arcsin_sign=True)), compat)


# --- compat vs fixed on generated motion ---------------------------------------------------------

def test_each_fix_moves_only_its_dims(walking):
    compat = hml263_features(walking)
    for fixes in (Fixes(hip_order=True), Fixes(frame0_root=True), Fixes(True, True, True)):
        other = hml263_features(walking, mode=fixes)
        allowed = dims_changed_by(fixes)
        frozen = np.setdiff1d(np.arange(263), allowed)
        assert np.array_equal(compat[:, frozen], other[:, frozen]), fixes
        assert (compat[:, allowed] != other[:, allowed]).any(axis=0).all(), fixes
    frame0 = hml263_features(walking, mode=Fixes(frame0_root=True))
    assert np.array_equal(compat[1:], frame0[1:]) and not np.array_equal(compat[0], frame0[0])


def test_heading_crossing_flips_one_frame_in_compat_only(crossing):
    compat, inter = hml263_features(crossing, return_intermediates=True)
    signfix = hml263_features(crossing, mode=Fixes(arcsin_sign=True))
    fixed = hml263_features(crossing, mode="fixed")
    differs = np.nonzero((compat != signfix).any(axis=0))[0]
    assert differs.tolist() == [0]
    rows = np.nonzero(compat[:, 0] != signfix[:, 0])[0]
    assert len(rows) == 1
    r = rows[0]
    assert compat[r, 0] == -signfix[r, 0] and abs(compat[r, 0]) > 0.01
    assert np.sign(compat[r - 1, 0]) == np.sign(compat[r + 1, 0]) == -np.sign(compat[r, 0])
    # there the root quaternion (w >= 0 by construction) changes hemisphere: y jumps from +-1 to -+1
    qy = inter["root_rotation"][:, 2]
    assert qy[r] * qy[r + 1] < 0 and np.abs(qy[r:r + 2]).min() > 0.99
    # a steady turn: fixed dim 0 keeps one sign after the frame-0 row, compat has one outlier
    assert len(np.unique(np.sign(fixed[1:, 0]))) == 1
    assert (np.sign(compat[1:, 0]) != np.sign(fixed[1:, 0])).sum() == 1
    # recovery drifts by centimetres after the flip in compat; fixed mode recovers the motion
    drift = np.abs(recover_from_ric(compat) - inter["global_positions"][:-1]).max()
    assert drift > 0.01
    again = hml263_features(recover_all_frames(fixed), mode="fixed")
    _assert_groups_close(again, fixed)


# --- round trips ---------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["compat", "fixed"])
def test_round_trip_features_recover_features(walking, mode):
    features, inter = hml263_features(walking, mode=mode, return_intermediates=True)
    joints = recover_all_frames(features)
    assert joints.shape == (120, 22, 3)
    if mode == "compat":  # recover_from_ric inverts the compat encoding exactly
        np.testing.assert_allclose(joints, inter["global_positions"], rtol=0, atol=1e-5)
    again = hml263_features(joints, mode=mode)
    _assert_groups_close(again, features)


# --- invariants on generated motion --------------------------------------------------------------

def _yaw(joints: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return joints @ rot.T


@pytest.mark.parametrize("change", ["translate", "yaw", "yaw_far", "scale"])
def test_features_invariant(walking, change):
    """Translation (x, y, z: the root is scaled about the origin, but every joint moves with it, and
    the floor and the frame-0 XZ origin take the shift out), yaw about the world y axis, and a
    uniform rescale (the retarget replaces bone lengths and divides the root by the leg ratio)."""
    moved = {"translate": walking + (12.5, -3.0, -40.0), "yaw": _yaw(walking, 2.0),
             "yaw_far": _yaw(walking + (30.0, 0, 5.0), -2.9), "scale": walking * 1.37}[change]
    base, other = hml263_features(walking), hml263_features(moved)
    np.testing.assert_allclose(other, base, rtol=0, atol=1e-5)
    assert np.array_equal(other[:, 259:], base[:, 259:])


def test_right_leg_sets_the_root_scale(walking):
    """Not invariant: lengthening the right shin rescales the root trajectory (quirk 10), the left
    shin does not."""
    def longer(joints, knee, ankle_chain):
        out = joints.copy()
        out[:, ankle_chain] += 0.2 * (joints[:, [ankle_chain[0]]] - joints[:, [knee]])
        return out
    base = hml263_features(walking)
    right = hml263_features(longer(walking, 5, [8, 11]))
    left = hml263_features(longer(walking, 4, [7, 10]))
    np.testing.assert_allclose(left[:, 1:3], base[:, 1:3], atol=1e-5)
    ratio = np.linalg.norm(right[:, 1:3], axis=1) / np.linalg.norm(base[:, 1:3], axis=1)
    assert np.all(ratio < 0.98)


def test_contacts_match_independent_recomputation(walking):
    features, inter = hml263_features(walking, return_intermediates=True)
    g = inter["global_positions"]
    d2 = np.sum(np.diff(g[:, [7, 10, 8, 11]], axis=0) ** 2, axis=-1)
    assert np.array_equal(features[:, 259:263], (d2 < 0.002).astype(np.float32))
    assert 0 < features[:, 259:263].mean() < 1


# --- short clips, errors, dtype, batching ----------------------------------------------------------

def test_two_and_three_frames(walking):
    for T in (2, 3):
        f = hml263_features(walking[:T])
        assert f.shape == (T - 1, 263) and np.isfinite(f).all()
    # quirk 8 is not reproduced: for T = 3 the 6D of joints that are not first links depends only
    # on the frame's own bones, so it equals the same frames' 6D in a longer clip
    others = [67 + 6 * (j - 1) + k for j in range(1, 22) if j not in (1, 2, 3, 13, 14) for k in range(6)]
    np.testing.assert_allclose(hml263_features(walking[:3])[:, others],
                               hml263_features(walking)[:2, others], atol=1e-6)


def test_errors():
    clip = walk(10)
    for T in (1, 0):
        with pytest.raises(ValueError, match=f"needs at least 2 frames, got {T}"):
            hml263_features(clip[:T])
    with pytest.raises(ValueError, match="clip 1: needs at least 2 frames, got 1"):
        hml263_features_batch([clip, clip[:1]])
    with pytest.raises(ValueError, match=r"shape \(T, 22, 3\)"):
        hml263_features(np.zeros((10, 24, 3)))
    bad = clip.copy()
    bad[4, 7, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        hml263_features(bad)
    bad = clip.copy()
    bad[6, 8] = bad[6, 5]
    with pytest.raises(ValueError, match=r"clip 2: frame 6: bone 5->8 has zero length"):
        hml263_features_batch([clip, clip, bad])


def test_output_dtype_and_shape(walking):
    f = hml263_features(walking)
    assert f.dtype == np.float32 and f.shape == (119, 263) and f.flags.c_contiguous


def test_batch_equals_single_bit_for_bit():
    clips = [walk(T, seed=i, turn=0.3 * (i % 3 - 1)) for i, T in
             enumerate((2, 3, 120, 50, 120, 1500, 7, 120, 2, 333))]
    for mode in ("compat", "fixed"):
        batch = hml263_features_batch(clips, mode=mode)
        assert len(batch) == len(clips)
        for clip, b in zip(clips, batch):
            single = hml263_features(clip, mode=mode)
            assert b.dtype == np.float32 and np.array_equal(b, single)
    assert hml263_features_batch([]) == []


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lengths=st.lists(st.integers(2, 60), min_size=1, max_size=5), seed=st.integers(0, 10_000),
       fixed=st.booleans())
def test_batch_equals_single_fuzz(lengths, seed, fixed):
    clips = [walk(T, seed=seed + i, turn=0.5, heading=seed % 7) for i, T in enumerate(lengths)]
    mode = "fixed" if fixed else "compat"
    batch = hml263_features_batch(clips, mode=mode)
    assert len(batch) == len(clips)
    for clip, b in zip(clips, batch):
        assert np.array_equal(b, hml263_features(clip, mode=mode))


def test_recover_batched_and_all_frames(walking):
    feats = np.stack([hml263_features(walking), hml263_features(walking[::-1].copy())])
    batched = recover_from_ric(feats)
    assert batched.shape == (2, 119, 22, 3)
    assert np.array_equal(batched[1], recover_from_ric(feats[1]))
    full = recover_all_frames(feats)
    assert full.shape == (2, 120, 22, 3) and np.array_equal(full[:, :-1], batched)


# --- the layout, on hand-built clips --------------------------------------------------------------

def test_layout_on_a_translating_rest_pose():
    speeds = np.array([0.01, 0.05, 0.0, 0.03, 0.02])  # m/frame; contact iff speed^2 < 0.002
    z = np.concatenate([[0.0], np.cumsum(speeds)])
    clip = rest_clip(len(z), root_z=z)
    f = hml263_features(clip)
    L = H.TARGET_BONE_LENGTHS
    height = L[4] + L[7]  # the left leg is the longer one: its ankle is the floor
    np.testing.assert_allclose(f[:, 0], 0, atol=1e-7)
    np.testing.assert_allclose(f[:, 1:3], np.stack([0 * speeds, speeds], -1), atol=1e-6)
    np.testing.assert_allclose(f[:, 3], height, atol=1e-6)
    ric = f[:, 4:67].reshape(-1, 21, 3)
    expected = clip[0, 1:] - clip[0, 0] * (1, 0, 1) - (0, 1.0 - height, 0)
    np.testing.assert_allclose(ric, np.broadcast_to(expected, ric.shape), atol=1e-6)
    np.testing.assert_allclose(ric[0, 0], (L[1], height, 0), atol=1e-6)  # dims 4:7 = left hip
    np.testing.assert_allclose(f[:, 67:193].reshape(-1, 21, 6),
                               np.broadcast_to([1, 0, 0, 0, 1, 0], (5, 21, 6)), atol=1e-6)
    vel = f[:, 193:259].reshape(-1, 22, 3)
    np.testing.assert_allclose(vel, np.broadcast_to(np.stack([0 * speeds, 0 * speeds, speeds], -1)[:, None],
                                                    vel.shape), atol=1e-6)
    contact = (speeds ** 2 < 0.002).astype(np.float32)
    assert np.array_equal(f[:, 259:263], np.repeat(contact[:, None], 4, axis=1))
    assert contact.tolist() == [1, 0, 1, 1, 1]


def test_dim0_is_minus_half_the_yaw_rate():
    """A rest pose turning left (positive yaw) at 0.04 rad/frame in place: away from the smoothing
    edges (80 frames) dim 0 is -0.02 and the RIC block is the rest pose."""
    T, omega = 201, 0.04
    f = hml263_features(rest_clip(T, yaw=omega * np.arange(T)))
    inner = slice(81, T - 82)
    np.testing.assert_allclose(f[inner, 0], -omega / 2, atol=1e-6)
    rest = hml263_features(rest_clip(3))[0, 4:67]
    np.testing.assert_allclose(f[inner, 4:67], np.broadcast_to(rest, f[inner, 4:67].shape), atol=1e-5)


def test_facing_exactly_minus_z_is_finite():
    """A body facing exactly -z: the reference's qbetween(forward, +z), and its IK for every bone
    along +-x or +-z, divide 0 by 0 (NaN). Here those are 180-degree turns about +y, the limit of
    a body turning towards -z."""
    def turned(angle):
        clip = rest_clip(60)
        if angle == np.pi:  # exactly: x and z negated
            clip[1:, :, [0, 2]] *= -1
        else:
            clip[1:] = _yaw(clip[1:] - clip[1:, :1] * (1, 0, 1), angle)
        return clip
    f, inter = hml263_features(turned(np.pi), return_intermediates=True)
    assert np.isfinite(f).all()
    assert np.array_equal(inter["root_rotation"][-1], [0.0, 0.0, 1.0, 0.0])
    rest = hml263_features(rest_clip(3))[0, 4:67]
    np.testing.assert_allclose(f[-5:, 4:67], np.broadcast_to(rest, (5, 63)), atol=1e-6)
    toe = f[-1, 67 + 6 * 9:67 + 6 * 10]  # joint 10 (+z axis) relative to the ankle: half a turn
    np.testing.assert_allclose(toe, [-1, 0, 0, 0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(hml263_features(turned(np.pi - 1e-7))[20:], f[20:], atol=1e-5)
