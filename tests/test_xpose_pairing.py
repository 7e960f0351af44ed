"""Two-person correspondence: the position rule (ours) and the release's facing rule, on scenes with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from stages.xpose.pairing import (
    apply_pairing, candidate_orders, facing_decisions, facing_order, facing_sines, frame_assignment,
    kinect_facing_normals, kinect_frames, kinect_pixel_centers, pair_persons,
)
from conftest import SHARED

UP = np.array([0.0, 1.0, 0.0])
EXPOSE_TO_KINECT = np.diag([-1.0, -1.0, 1.0])  # OpenCV camera (x right, y down) <-> Kinect space (x left, y up)
F_PX, CX, CY = 1060.0, 960.0, 540.0
SIDE_BY_SIDE = ((0.0, 0.0), [(-0.5, 0.0, 3.0), (0.5, 0.0, 3.2)])
FACING_EACH_OTHER = ((np.pi / 2, -np.pi / 2), [(-0.45, 0.0, 3.0), (0.45, 0.0, 3.0)])
ANGLED = ((0.6, -0.6), [(-0.5, 0.0, 3.0), (0.5, 0.0, 3.1)])  # both turned 34 degrees towards each other


def body(root: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Kinect-25 and SMPL-X-55 joints (Kinect space) of an upright person; yaw 0 faces the camera (-z)."""
    forward = np.array([-np.sin(yaw), 0.0, -np.cos(yaw)])
    left = np.cross(UP, forward)  # the person's left
    k = np.tile(root, (25, 1))
    k[4], k[8] = root + 0.5 * UP + 0.18 * left, root + 0.5 * UP - 0.18 * left  # ShoulderLeft / Right
    x = np.tile(root, (55, 1))
    x[16], x[17] = root + 0.45 * UP + 0.17 * left, root + 0.45 * UP - 0.17 * left  # l / r shoulder
    return k, x


def scene(layout, frames: int = 40, noise: float = 0.0, px_noise: float = 0.0, seed: int = 0,
          expose_frame: str = "camera"):
    """expose_joints (F,2,55,3), kinect_joints (F,2,25,3), expose_xy (F,2,2), kinect_xy (F,2,2); slots in truth order."""
    yaws, roots = layout
    rng = np.random.default_rng(seed)
    K = np.zeros((frames, 2, 25, 3))
    X = np.zeros((frames, 2, 55, 3))
    for p in range(2):
        K[:, p], X[:, p] = body(np.asarray(roots[p], float), yaws[p])
    K += rng.normal(scale=noise, size=K.shape)
    X += rng.normal(scale=noise, size=X.shape)
    base = K[:, :, 0]
    kinect_xy = np.stack([CX - F_PX * base[..., 0] / base[..., 2], CY - F_PX * base[..., 1] / base[..., 2]], -1)
    cam = X[:, :, 0] @ EXPOSE_TO_KINECT.T  # pelvis in the ExPose camera frame, projected like ExPose would
    expose_xy = np.stack([CX + F_PX * cam[..., 0] / cam[..., 2], CY + F_PX * cam[..., 1] / cam[..., 2]], -1)
    expose_xy += rng.normal(scale=px_noise, size=expose_xy.shape)
    if expose_frame == "camera":
        X = X @ EXPOSE_TO_KINECT.T
    return X, K, expose_xy, kinect_xy


# -- position rule ------------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", [SIDE_BY_SIDE, FACING_EACH_OTHER, ANGLED])
def test_position_rule_recovers_whole_sequence_swap(layout):
    X, K, exy, kxy = scene(layout, px_noise=8.0)
    assert (pair_persons(exy, kxy).order == [0, 1]).all()
    swapped = pair_persons(exy[:, ::-1], kxy)
    assert (swapped.order == [1, 0]).all() and swapped.swapped.all()
    assert swapped.margin > 100  # mean px advantage over the wrong assignment
    np.testing.assert_array_equal(apply_pairing(X[:, ::-1], swapped.order), X)
    assert swapped.frame_consistency == 1.0 and not swapped.single_person.any()


def test_position_rule_frame_scope_follows_per_frame_swaps():
    X, K, exy, kxy = scene(SIDE_BY_SIDE, px_noise=5.0, seed=1)
    flip = np.zeros(len(exy), bool)
    flip[[3, 7, 8, 20]] = True
    exy_mixed = np.where(flip[:, None, None], exy[:, ::-1], exy)
    per_frame = pair_persons(exy_mixed, kxy, scope="frame")
    np.testing.assert_array_equal(per_frame.order[:, 0], flip.astype(int))
    once = pair_persons(exy_mixed, kxy, scope="sequence")
    assert (once.order == [0, 1]).all()  # the majority order
    assert once.frame_consistency == pytest.approx(1 - 4 / 40)
    assert "4 of 40 frames prefer another assignment" in once.notes[0]
    assert per_frame.frame_consistency == 1.0


def test_position_rule_with_absent_bodies_and_slots():
    X, K, exy, kxy = scene(SIDE_BY_SIDE, frames=30, px_noise=5.0, seed=2)
    exy, kxy = exy[:, ::-1].copy(), kxy.copy()  # truth: body 0 is slot 1
    kxy[::2, 1] = np.nan  # Kinect body 1 lost on every other frame
    exy[5:10, 1] = np.nan  # ExPose misses body 0 on frames 5-9
    for scope in ("sequence", "frame"):
        pairing = pair_persons(exy, kxy, scope=scope)
        assert (pairing.order == [1, 0]).all(), scope
    assert pairing.single_person.sum() == 15 + 3  # Kinect frames 0, 2, ..., 28 + ExPose frames 5, 7, 9
    # Frames 6 and 8 see ExPose's body 1 and Kinect's body 0 only: a forced (wrong) match, so frame
    # scope takes the sequence's assignment there.
    assert pairing.decidable.sum() == 28 and not pairing.decidable[[6, 8]].any()
    assert pairing.frame_order[6].tolist() == [0, 1]
    present = np.ones((30, 2), bool)
    present[:, 1] = False
    masked = pair_persons(exy, kxy, expose_present=present)  # only slot 0 (= body 1) is usable
    assert masked.order[0].tolist() == [1, 0] and masked.single_person.all()


def test_single_person():
    X, K, exy, kxy = scene(SIDE_BY_SIDE, frames=10)
    kinect = kxy[:, :1]  # one Kinect body ...
    expose = np.full_like(exy, np.nan)
    expose[:, 1] = exy[:, 0]  # ... detected in ExPose slot 1
    pairing = pair_persons(expose, kinect)
    assert pairing.order.shape == (10, 1) and (pairing.order == 1).all()
    assert pairing.single_person.all() and not pairing.decidable.any()
    assert "no frame with a choice" in pairing.notes[0]
    assert (pair_persons(expose, kinect, scope="frame").order == 1).all()


def test_frame_assignment_matches_hungarian():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(3)
    for S, K in ((2, 2), (3, 2), (2, 3), (3, 3)):
        costs = rng.uniform(0, 500, size=(50, S, K))
        orders, margin = frame_assignment(costs)
        for f in range(50):
            rows, cols = linear_sum_assignment(costs[f])
            want = np.full(K, -1)
            want[cols] = rows
            np.testing.assert_array_equal(orders[f], want)
        assert (margin >= 0).all()
    assert candidate_orders(2, 2).tolist() == [[0, 1], [1, 0]]
    assert candidate_orders(1, 2).tolist() == [[0, -1], [-1, 0]]


def test_cost_versus_majority_vote():
    kxy = np.tile([[100.0, 500.0], [300.0, 500.0]], (10, 1, 1))
    exy = kxy.copy()
    exy[:6] = [[190.0, 500.0], [210.0, 500.0]]  # 6 frames barely prefer the identity (40 px)
    exy[6:] = kxy[6:, ::-1]  # 4 frames clearly prefer the swap (400 px)
    assert (pair_persons(exy, kxy, vote="cost").order == [1, 0]).all()
    majority = pair_persons(exy, kxy, vote="majority")
    assert (majority.order == [0, 1]).all() and majority.margin == 2  # 6 votes against 4
    with pytest.raises(ValueError, match="vote"):
        pair_persons(exy, kxy, vote="median")


def test_kinect_pixel_centers():
    color = np.zeros((2, 6, 25, 2))
    color[..., 0] = np.arange(25) + 100.0 * np.arange(2)[:, None, None]
    color[..., 1] = 50.0 + np.arange(25)
    color[1, 2] = np.nan  # body 1 absent in frame 2
    spine = kinect_pixel_centers(color, [0, 2, 4])
    assert spine.shape == (3, 2, 2)
    np.testing.assert_allclose(spine[0], [[0.0, 50.0], [100.0, 50.0]])  # SpineBase (0, 50) counts: y is not 0
    assert np.isnan(spine[1, 1]).all() and np.isfinite(spine[1, 0]).all()
    box = kinect_pixel_centers(color, [0, 2], mode="box", scale=0.5)
    np.testing.assert_allclose(box[0], [[6.0, 31.0], [56.0, 31.0]])  # box centres (12, 62), (112, 62) halved
    assert np.isnan(box[1, 1]).all()
    with pytest.raises(ValueError, match="mode"):
        kinect_pixel_centers(color, [0], mode="head")


def test_kinect_frames_layout():
    joints = np.arange(2 * 5 * 25 * 3, dtype=float).reshape(2, 5, 25, 3)
    valid = np.ones((2, 5), bool)
    valid[1, 4] = False
    got = kinect_frames(joints[:1], valid[:1], [0, 4], persons=2)
    assert got.shape == (2, 2, 25, 3) and np.isnan(got[:, 1]).all()
    np.testing.assert_array_equal(got[1, 0], joints[0, 4])
    assert np.isnan(kinect_frames(joints, valid, [4])[0, 1]).all()


def test_apply_pairing():
    arr = np.arange(3 * 2 * 4).reshape(3, 2, 4)
    order = np.array([[0, 1], [1, 0], [1, -1]])
    out = apply_pairing(arr, order)
    np.testing.assert_array_equal(out[1], arr[1, ::-1])
    np.testing.assert_array_equal(out[2, 0], arr[2, 1])
    assert (out[2, 1] == 0).all()
    assert np.isnan(apply_pairing(arr.astype(float), order)[2, 1]).all()
    np.testing.assert_array_equal(apply_pairing(arr, np.array([1, 0])), arr[:, ::-1])
    with pytest.raises(ValueError, match="slot 2"):
        apply_pairing(arr, np.array([2, 0]))


# -- facing rule (the release's), what it actually does -----------------------------------------------
def test_facing_rule_angled_layout_is_inverted_in_the_expose_camera_frame():
    X, K, *_ = scene(ANGLED, noise=0.01)
    assert (facing_decisions(X, K) == -1).all()  # consistent order, yet the rule says "swap"
    assert (facing_decisions(X[:, ::-1], K) == 1).all()  # swapped slots, yet it says "keep"
    assert (facing_sines(X, K) > 0.8).all()  # decidable: the normals are ~69 degrees apart
    Xk, Kk, *_ = scene(ANGLED, noise=0.01, expose_frame="kinect")  # ExPose joints taken into Kinect space first
    assert (facing_decisions(Xk, Kk) == 1).all() and (facing_decisions(Xk[:, ::-1], Kk) == -1).all()
    mirrored = Xk.copy()
    mirrored[:, :, [16, 17]] = Xk[:, :, [17, 16]]  # a left/right mix-up on both sides cancels out
    assert (facing_decisions(mirrored, Kk) == 1).all()


@pytest.mark.parametrize("layout", [SIDE_BY_SIDE, FACING_EACH_OTHER])
def test_facing_rule_is_noise_for_parallel_normals(layout):
    X, K, *_ = scene(layout, frames=400, noise=0.01, seed=4, expose_frame="kinect")
    d = facing_decisions(X, K)
    assert 0.35 < (d == 1).mean() < 0.65  # a coin flip, whatever the true order
    assert np.median(facing_sines(X, K)) < 0.15


def test_facing_rule_undecided_and_variants():
    X, K, *_ = scene(ANGLED, frames=6, expose_frame="kinect")
    X[2, 1] = np.nan  # ExPose misses a person: undecided, kept
    K[4, 0] = 0.0  # the release's zero-filled missing Kinect body: cross products are 0
    d = facing_decisions(X, K)
    assert d.tolist() == [1, 1, 0, 1, 0, 1]
    X[:, :] = X[:, ::-1]
    d = facing_decisions(X, K)
    d[0] = 1  # pretend frame 0 decided "keep"
    np.testing.assert_array_equal(facing_order(d, "frame")[:, 0], [0, 1, 0, 1, 0, 1])
    assert (facing_order(d, "first") == [0, 1]).all()  # MUGL: frame 0 for the whole sequence
    with pytest.raises(ValueError, match="variant"):
        facing_order(d, "last")


def test_agreement_between_facing_and_position():
    X, K, exy, kxy = scene(ANGLED, frames=20, px_noise=5.0, expose_frame="kinect")
    X[3, 0] = np.nan  # facing undecided in frame 3
    kxy[5, 1] = np.nan  # frame 5: position still decidable (two slots, one body)
    good = pair_persons(exy, kxy, expose_joints=X, kinect_joints=K)
    assert good.agreement == 1.0 and good.agreement_frames == 19
    Xc, Kc, *_ = scene(ANGLED, frames=20, expose_frame="camera")
    bad = pair_persons(exy, kxy, expose_joints=Xc, kinect_joints=Kc)
    assert bad.agreement == 0.0 and bad.agreement_frames == 20
    partly = Xc.copy()
    partly[:5] = X[:5]  # 5 of 20 frames in the frame where the rule works
    assert pair_persons(exy, kxy, expose_joints=partly, kinect_joints=Kc).agreement == pytest.approx(4 / 19)
    facing = pair_persons(exy, kxy, expose_joints=Xc, kinect_joints=Kc, method="facing")
    assert (facing.order == [1, 0]).all() and facing.scope == "frame"  # the release would swap every frame
    assert facing.summary()["swapped_frames"] == 20
    only_facing = pair_persons(expose_joints=X, kinect_joints=K, method="facing_first")
    assert (only_facing.order == [0, 1]).all() and only_facing.agreement is None
    with pytest.raises(ValueError, match="needs expose_joints"):
        pair_persons(exy, kxy, method="facing")
    with pytest.raises(ValueError, match="needs expose_xy"):
        pair_persons(expose_joints=X, kinect_joints=K)


@pytest.mark.skipif(not (SHARED / "samples" / "ntu").is_dir(), reason="needs /work/shared samples")
def test_facing_rule_on_the_real_two_person_sample():
    """Real Kinect bodies (handshake, C003 R002): the normals are far from parallel, so the rule decides
    every frame, and with the ExPose side in its camera frame it decides "swap" for the true order."""
    from stages.readers.ntu import read_ntu

    clip = read_ntu(SHARED / "samples" / "ntu" / "S001C003P008R002A058.skeleton")
    K = kinect_frames(clip.joints, clip.valid, np.arange(0, clip.frames, 4))
    n = kinect_facing_normals(K)
    cosine = (n[:, 0] * n[:, 1]).sum(-1) / np.linalg.norm(n[:, 0], axis=-1) / np.linalg.norm(n[:, 1], axis=-1)
    assert (np.abs(cosine) < 0.6).all()  # ~110 degrees apart, not anti-parallel
    X = np.zeros(K.shape[:2] + (55, 3))  # a perfect ExPose estimate of the same bodies, OpenCV camera frame
    X[:, :, [0, 16, 17]] = K[:, :, [0, 4, 8]] @ EXPOSE_TO_KINECT.T
    assert (facing_decisions(X, K) == -1).all()
    assert (facing_decisions(X @ EXPOSE_TO_KINECT.T, K) == 1).all()
