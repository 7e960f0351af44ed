"""Global trajectory for ExPose frames: Kinect SpineBase / wrists and HumanAct12 pelvis / wrists."""

from __future__ import annotations

import numpy as np
import pytest

from stages.xpose.trajectory import frame_index, humanact12_root, kinect_trajectory, take_frames


def coded_joints(P: int, T: int, J: int) -> np.ndarray:
    """joints[p, t, j] = (1000 p + t, j, -t): every value tells where it came from."""
    p, t, j = np.meshgrid(np.arange(P), np.arange(T), np.arange(J), indexing="ij")
    return np.stack([1000.0 * p + t, j.astype(float), -t.astype(float)], axis=-1)


def test_kinect_trajectory_exact_values_at_stride():
    joints = coded_joints(2, 12, 25)
    valid = np.ones((2, 12), bool)
    out = kinect_trajectory(joints, valid, np.arange(0, 12, 4))
    assert out["root"].shape == (2, 3, 3) and out["wrists"].shape == (2, 3, 2, 3) and out["valid"].all()
    np.testing.assert_array_equal(out["root"][1], [[1000, 0, 0], [1004, 0, -4], [1008, 0, -8]])  # absolute
    np.testing.assert_array_equal(out["wrists"][0, 2], [[8, 6, -8], [8, 10, -8]])  # WristLeft 6, WristRight 10
    assert out["frame_ids"].tolist() == [0, 4, 8] and out["out_of_range"] == 0


def test_kinect_trajectory_missing_bodies_and_padding():
    joints = coded_joints(1, 10, 25).astype(np.float32)
    valid = np.ones((1, 10), bool)
    valid[0, 4] = False  # the reader marks the frame invalid
    joints[0, 8, 10] = np.nan  # a NaN wrist makes the frame invalid too
    out = kinect_trajectory(joints, valid, [0, 4, 8], persons=2)
    assert out["valid"].tolist() == [[True, False, False], [False, False, False]]
    assert np.isnan(out["root"][0, 1:]).all() and np.isnan(out["root"][1]).all()
    assert out["root"].dtype == np.float64
    with pytest.raises(ValueError, match="2 bodies do not fit persons=1"):
        kinect_trajectory(np.zeros((2, 3, 25, 3)), np.ones((2, 3), bool), [0], persons=1)


def test_frame_ids_past_the_end():
    joints = coded_joints(2, 10, 25)
    valid = np.ones((2, 10), bool)
    with pytest.raises(ValueError, match=r"2 frame ids are past the source's 10 frames \(first: 12\)"):
        kinect_trajectory(joints, valid, [0, 4, 8, 12, 16])
    out = kinect_trajectory(joints, valid, [0, 4, 8, 12, 16], out_of_range="nan")
    assert out["out_of_range"] == 2
    assert out["valid"][:, :3].all() and not out["valid"][:, 3:].any()
    assert np.isnan(out["root"][:, 3:]).all()
    with pytest.raises(ValueError, match="negative frame id -4"):
        kinect_trajectory(joints, valid, [-4, 0], out_of_range="nan")
    with pytest.raises(ValueError, match="integer frame ids"):
        frame_index(np.array([0.5]), 10)


def test_no_kinect_bodies():
    out = kinect_trajectory(np.zeros((0, 5, 25, 3)), np.zeros((0, 5), bool), [0, 4], persons=2)
    assert out["root"].shape == (2, 2, 3) and not out["valid"].any()


def test_take_frames_shapes():
    arr = np.arange(2 * 5 * 2, dtype=float).reshape(2, 5, 2)
    got = take_frames(arr, [4, 0, 6], out_of_range="nan")
    np.testing.assert_array_equal(got[:, :2], arr[:, [4, 0]])
    assert np.isnan(got[:, 2]).all()


def test_humanact12_root():
    joints = coded_joints(1, 9, 24)[0]  # (T, 24, 3)
    out = humanact12_root(joints, [0, 4, 8])
    np.testing.assert_array_equal(out["root"][0], [[0, 0, 0], [4, 0, -4], [8, 0, -8]])
    np.testing.assert_array_equal(out["wrists"][0, 1], [[4, 20, -4], [4, 21, -4]])  # SMPL 20 left, 21 right
    joints[4, 3] = np.nan
    assert humanact12_root(joints, [0, 4, 8])["valid"].tolist() == [[True, False, True]]
    with pytest.raises(ValueError, match="humanact12_root"):
        humanact12_root(joints, [9])
    with pytest.raises(ValueError, match="expected joints"):
        humanact12_root(np.zeros((9, 24)), [0])
