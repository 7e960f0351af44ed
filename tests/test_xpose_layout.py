"""Xpose selection (class lists, views, labels, crop/pad) and the DSAG / ACTOR layouts."""

from __future__ import annotations

import numpy as np
import pytest

from stages.geometry.rotations import axis_angle_to_matrix
from stages.body.models import default_rest_joints
from stages.xpose import layout, selection


def test_class_lists_match_the_release_and_the_paper_wording():
    released = selection.CLASS_LISTS["released94"]
    assert len(released) == 94
    assert not set(released) & (set(range(50, 61)) | set(range(106, 121)))
    no_contact = selection.CLASS_LISTS["no_contact"]
    assert 58 not in no_contact and 59 in no_contact and 60 in no_contact and 1 in no_contact
    assert len(no_contact) == 120 - len(selection.CONTACT_CLASSES)
    assert selection.label_of(61, "released94", "position0") == 49
    assert selection.label_of(61, "released94", "ntu1") == 61
    assert selection.label_of(61, "released94", "ntu0") == 60
    with pytest.raises(ValueError, match="label space"):
        selection.label_of(1, "released94", "one-based")


def test_keep_reason_filters_class_and_front_views():
    assert selection.keep_reason("S001C003P001R001A001", "released94", selection.FRONT_VIEWS) is None
    assert selection.keep_reason("S001C002P001R002A001", "released94", selection.FRONT_VIEWS) is None
    assert "view C001R001" in selection.keep_reason("S001C001P001R001A001", "released94", selection.FRONT_VIEWS)
    assert "class A058" in selection.keep_reason("S001C003P001R001A058", "released94", selection.FRONT_VIEWS)
    assert selection.keep_reason("S001C003P001R001A059", "no_contact", ()) is None
    assert selection.cross_setup_split("S002C003P001R001A001") == "train"
    assert selection.cross_setup_split("S001C003P001R001A001") == "test"


def test_crop_pad_and_the_released_length():
    arrays, n = selection.crop_or_pad({"a": np.arange(5.0), "v": np.ones(5, bool)}, 8, fill={"v": False})
    assert n == 5 and arrays["a"].tolist() == [0, 1, 2, 3, 4, 0, 0, 0] and arrays["v"].sum() == 5
    arrays, n = selection.crop_or_pad({"a": np.arange(10.0)}, 4)
    assert n == 4 and arrays["a"].tolist() == [0, 1, 2, 3]
    assert selection.released_length(75, 75) == 74 and selection.released_length(40, 75) == 40
    code = selection.length_code(64, 64)[:, 0]
    assert code[0] == 0 and code[-1] == 1 and np.isclose(code[62], 62 / 63)
    short = selection.length_code(10, 64)[:, 0]
    assert np.isclose(short[5], 0.5) and (short[10:] == 1).all()


def _sequence(T=6, seed=0):
    rng = np.random.default_rng(seed)
    R = axis_angle_to_matrix(rng.normal(scale=0.3, size=(T, 2, 52, 3))).astype(np.float32)
    valid = np.ones((T, 2), bool)
    valid[4:, 1] = False
    rest = np.stack([default_rest_joints("smplh52"), default_rest_joints("smplh52") * 1.1])
    root = rng.normal(size=(T, 2, 3)).astype(np.float32)
    return R, valid, rest, root


def test_identity_pose_reproduces_the_rest_skeleton():
    rest = default_rest_joints("smplh52")[None]
    x = layout.local_joints(np.broadcast_to(np.eye(3, dtype=np.float32), (3, 1, 52, 3, 3)), rest)
    np.testing.assert_allclose(x[1, 0], rest[0], atol=1e-6)


def test_dsag_arrays_layout():
    R, valid, rest, root = _sequence()
    d = layout.dsag_arrays(R, valid, rest, root, n_real=6)
    assert d["x"].shape == (6, 2, 52, 3) and d["rot6d"].shape == (6, 2, 52, 6)
    np.testing.assert_allclose(d["rot6d"], R[..., :, :2].reshape(6, 2, 52, 6), atol=1e-7)  # interleaved columns
    np.testing.assert_array_equal(d["root_residual"][:, :3], d["root"][:, 0, 0])
    np.testing.assert_allclose(d["root_residual"][:4, 3:], root[:4, 1] - root[:4, 0], atol=1e-6)
    np.testing.assert_array_equal(d["root"][4:, 1], 0.0)  # absent person-2 frames
    np.testing.assert_array_equal(d["wrists"][:, :3], d["x"][:, 0, 21])
    np.testing.assert_array_equal(d["wrists"][:, 3:6], d["x"][:, 0, 20])
    assert (d["x"][4:, 1] == 0).all() and d["length_code"][-1, 0] == 1


def test_actor_arrays_are_axis_angle_and_frame0_relative():
    R, valid, rest, root = _sequence()
    a = layout.actor_arrays(R, valid, rest, root, n_real=5)
    assert a["poses"].shape == (5, 156) and a["joints3D"].shape == (5, 52, 3)
    np.testing.assert_allclose(axis_angle_to_matrix(a["poses"].reshape(5, 52, 3)), R[:5, 0], atol=1e-5)
    x0 = layout.local_joints(R[:1, :1], rest[:1])[0, 0]
    np.testing.assert_allclose(a["joints3D"][0], x0, atol=1e-5)


def test_expose_to_kinect_is_a_proper_rotation_applied_to_the_root_only():
    C = layout.EXPOSE_TO_KINECT
    np.testing.assert_allclose(C @ C.T, np.eye(3)) and np.testing.assert_allclose(np.linalg.det(C), 1.0)
    R, *_ = _sequence()
    out = layout.expose_root_to_kinect(R)
    np.testing.assert_array_equal(out[..., 1:, :, :], R[..., 1:, :, :])
    np.testing.assert_allclose(out[..., 0, :, :], C @ R[..., 0, :, :], atol=1e-6)
