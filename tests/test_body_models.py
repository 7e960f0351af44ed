"""stages.body.models: the smplx loader on tiny synthetic model files, and the default skeleton."""

from __future__ import annotations


import numpy as np
import pytest
from synthetic_body_model import PARENTS, write_synthetic_model

from stages.body.models import (
    DEFAULT_REST_PROVENANCE,
    SMPL24_JOINT_NAMES,
    SMPL24_PARENTS,
    SMPLH52_PARENTS,
    SMPLX55_PARENTS,
    WINTER_HEAD_JOINT_TO_VERTEX,
    BodyModelConfig,
    BodyModelError,
    BodyModelFileNotFound,
    default_rest_joints,
    default_rest_offsets,
    default_rest_provenance,
    joints_from_pose,
    load_body_model,
    rest_joints,
)


N_BODY = {"smpl": 23, "smplh": 21, "smplx": 21}
N_JOINTS = {"smpl": 24, "smplh": 52, "smplx": 55}
# (model type, writer options): every container the real releases use, plus SMPL as .npz.
VARIANTS = [
    ("smpl", {}),
    ("smpl", {"fmt": "npz"}),
    ("smplh", {}),
    ("smplh", {"layout": "amass"}),
    ("smplx", {}),
]
VARIANT_IDS = ["smpl-pkl", "smpl-npz", "smplh-pkl", "smplh-amass-npz", "smplx-npz"]


def rodrigues(axis_angle) -> np.ndarray:
    v = np.asarray(axis_angle, dtype=np.float64)
    theta = np.linalg.norm(v)
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def descendants(parents, joint) -> set[int]:
    out = {joint}
    for j, p in enumerate(parents):  # parents precede children in all three trees
        if p in out:
            out.add(j)
    return out


def load(tmp_path, model_type, dtype="float64", **writer):
    synth = write_synthetic_model(tmp_path / "models", model_type, **writer)
    folder = tmp_path / "models"
    model = load_body_model(BodyModelConfig(model_type, folder, dtype=dtype))
    assert model.path == synth.path
    return model, synth


def zero_pose(model_type, frames):
    return np.zeros((frames, 3)), np.zeros((frames, 3 * N_BODY[model_type]))


# -- loading and shapes --------------------------------------------------------------------------


@pytest.mark.parametrize("model_type,writer", VARIANTS, ids=VARIANT_IDS)
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_loader_returns_frames_joints_xyz(tmp_path, model_type, writer, dtype):
    model, _ = load(tmp_path, model_type, dtype, **writer)
    assert model.num_joints == N_JOINTS[model_type]
    assert model.num_betas == 10
    assert model.parents == PARENTS[model_type]
    rng = np.random.default_rng(1)
    frames = 7
    joints = joints_from_pose(model, rng.normal(scale=0.4, size=(frames, 3)),
                              rng.normal(scale=0.4, size=(frames, 3 * N_BODY[model_type])),
                              rng.normal(size=10), rng.normal(size=(frames, 3)))
    assert joints.shape == (frames, N_JOINTS[model_type], 3)
    assert joints.dtype == np.dtype(dtype)
    assert np.isfinite(joints).all()
    assert model.model_type in model.provenance and model.path.name in model.provenance


def test_kinematic_trees_match_the_reference_notes():
    # shared/docs/sources.md §6.2 and §6.3, written out
    assert SMPLH52_PARENTS == (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
                               20, 22, 23, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35,
                               21, 37, 38, 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50)
    assert SMPLX55_PARENTS == (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
                               15, 15, 15, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35,
                               20, 37, 38, 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53)
    assert len(SMPL24_JOINT_NAMES) == len(SMPL24_PARENTS) == 24


# -- what the joints are -------------------------------------------------------------------------


@pytest.mark.parametrize("model_type,writer", VARIANTS, ids=VARIANT_IDS)
def test_zero_pose_and_betas_give_regressed_template(tmp_path, model_type, writer):
    model, synth = load(tmp_path, model_type, **writer)
    expected = synth.arrays["J_regressor"] @ synth.arrays["v_template"]
    go, body = zero_pose(model_type, 3)
    joints = joints_from_pose(model, go, body)
    np.testing.assert_allclose(joints, np.broadcast_to(expected, joints.shape), atol=1e-6)
    np.testing.assert_allclose(rest_joints(model), expected, atol=1e-6)
    shift = np.array([[0.5, -1.0, 2.0], [0.0, 0.0, 0.0], [-3.0, 0.25, 1.0]])
    moved = joints_from_pose(model, go, body, transl=shift)
    np.testing.assert_allclose(moved, joints + shift[:, None, :], atol=1e-6)


@pytest.mark.parametrize("model_type,writer", VARIANTS, ids=VARIANT_IDS)
def test_betas_move_joints_as_shapedirs_predict(tmp_path, model_type, writer):
    model, synth = load(tmp_path, model_type, **writer)
    reg, tmpl, dirs = (synth.arrays[k] for k in ("J_regressor", "v_template", "shapedirs"))
    betas = np.random.default_rng(2).normal(scale=2.0, size=10)
    expected = reg @ (tmpl + dirs[:, :, :10] @ betas)
    assert np.abs(expected - reg @ tmpl).max() > 1e-2  # the betas do move the joints
    go, body = zero_pose(model_type, 2)
    joints = joints_from_pose(model, go, body, betas)
    np.testing.assert_allclose(joints, np.broadcast_to(expected, joints.shape), atol=1e-5)
    np.testing.assert_allclose(rest_joints(model, betas), expected, atol=1e-5)
    # per-frame betas (ExPose gives one shape vector per frame), and zero-padding of short betas
    per_frame = np.stack([betas, np.zeros(10)])
    joints = joints_from_pose(model, go, body, per_frame)
    np.testing.assert_allclose(joints[0], expected, atol=1e-5)
    np.testing.assert_allclose(joints[1], reg @ tmpl, atol=1e-5)
    short = joints_from_pose(model, go, body, betas[:4])
    np.testing.assert_allclose(short[0], reg @ (tmpl + dirs[:, :, :4] @ betas[:4]), atol=1e-5)


@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_global_orient_rotates_about_the_pelvis(tmp_path, model_type):
    model, _ = load(tmp_path, model_type)
    rest = rest_joints(model)
    go, body = zero_pose(model_type, 1)
    aa = np.array([0.3, -1.1, 0.5])
    go[0] = aa
    joints = joints_from_pose(model, go, body, transl=[[0.1, 0.2, 0.3]])[0]
    expected = (rest - rest[0]) @ rodrigues(aa).T + rest[0] + [0.1, 0.2, 0.3]
    np.testing.assert_allclose(joints, expected, atol=1e-5)


@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_a_knee_rotation_moves_only_the_shin_and_foot(tmp_path, model_type):
    model, _ = load(tmp_path, model_type)
    rest = rest_joints(model)
    go, body = zero_pose(model_type, 1)
    knee = SMPL24_JOINT_NAMES.index("left_knee")
    aa = np.array([1.2, 0.0, 0.3])
    body[0, 3 * (knee - 1):3 * knee] = aa
    joints = joints_from_pose(model, go, body)[0]
    moved = descendants(model.parents, knee) - {knee}
    assert moved == {7, 10}  # left ankle, left foot
    still = [j for j in range(model.num_joints) if j not in moved]
    np.testing.assert_allclose(joints[still], rest[still], atol=1e-5)
    np.testing.assert_allclose(joints[sorted(moved)],
                               (rest[sorted(moved)] - rest[knee]) @ rodrigues(aa).T + rest[knee], atol=1e-5)


@pytest.mark.parametrize("model_type,writer", [("smplh", {}), ("smplh", {"layout": "amass"}), ("smplx", {})],
                         ids=["smplh-pkl", "smplh-amass-npz", "smplx-npz"])
def test_hand_pose_moves_only_that_finger(tmp_path, model_type, writer):
    model, _ = load(tmp_path, model_type, **writer)
    rest = rest_joints(model)
    go, body = zero_pose(model_type, 1)
    left = np.zeros((1, 45))
    left[0, 3:6] = (0.0, 0.0, 0.9)  # second joint of the left index finger
    joints = joints_from_pose(model, go, body, left_hand_pose=left)[0]
    first_left = 22 if model_type == "smplh" else 25
    finger_joint = first_left + 1
    moved = descendants(model.parents, finger_joint) - {finger_joint}
    assert moved == {first_left + 2}
    still = [j for j in range(model.num_joints) if j not in moved]
    np.testing.assert_allclose(joints[still], rest[still], atol=1e-5)
    assert np.abs(joints[first_left + 2] - rest[first_left + 2]).max() > 1e-3


def test_hand_mean_is_added_unless_flat(tmp_path):
    synth = write_synthetic_model(tmp_path, "smplh")
    flat = load_body_model(BodyModelConfig("smplh", synth.path, flat_hand_mean=True))
    mean = load_body_model(BodyModelConfig("smplh", synth.path, flat_hand_mean=False))
    go, body = zero_pose("smplh", 1)
    a, b = joints_from_pose(flat, go, body), joints_from_pose(mean, go, body)
    np.testing.assert_allclose(a[0, :22], b[0, :22], atol=1e-6)  # body unchanged
    assert np.abs(a[0, 22:] - b[0, 22:]).max() > 1e-3  # fingers curled by the mean pose


def test_pose_blend_shapes_do_not_move_joints_and_chunking_is_invisible(tmp_path):
    synth = write_synthetic_model(tmp_path / "a", "smplx")
    arrays = dict(np.load(synth.path))
    arrays["posedirs"] = np.zeros_like(arrays["posedirs"])
    no_posedirs = tmp_path / "b" / synth.path.name
    no_posedirs.parent.mkdir()
    np.savez(no_posedirs, **arrays)
    rng = np.random.default_rng(3)
    frames = 11
    args = (rng.normal(scale=0.5, size=(frames, 3)), rng.normal(scale=0.5, size=(frames, 63)),
            rng.normal(size=10), rng.normal(size=(frames, 3)))
    extra = dict(left_hand_pose=rng.normal(scale=0.3, size=(frames, 45)),
                 right_hand_pose=rng.normal(scale=0.3, size=(frames, 45)),
                 jaw_pose=rng.normal(scale=0.2, size=(frames, 3)),
                 expression=rng.normal(size=(frames, 10)))

    def run(path, **config):
        return joints_from_pose(load_body_model(BodyModelConfig("smplx", path, dtype="float64", **config)),
                                *args, **extra)

    whole = run(synth.path)
    np.testing.assert_allclose(run(no_posedirs), whole, rtol=0, atol=1e-12)
    # Chunks change only BLAS rounding (bitwise results depend on chunk_frames, so keep it fixed)
    np.testing.assert_allclose(run(synth.path, chunk_frames=3), whole, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run(synth.path), whole)  # same settings: same bytes
    empty = joints_from_pose(load_body_model(BodyModelConfig("smplx", synth.path)),
                             np.zeros((0, 3)), np.zeros((0, 63)))
    assert empty.shape == (0, 55, 3)


# -- errors --------------------------------------------------------------------------------------


def test_missing_model_file_names_the_path(tmp_path):
    missing = tmp_path / "SMPLH_MALE.pkl"
    with pytest.raises(BodyModelFileNotFound, match="SMPLH_MALE.pkl"):
        load_body_model(BodyModelConfig("smplh", missing, gender="male"))
    with pytest.raises(FileNotFoundError, match=r"SMPLX_FEMALE\.npz"):
        load_body_model(BodyModelConfig("smplx", tmp_path, gender="female"))


@pytest.mark.parametrize("model_type,writer", VARIANTS, ids=VARIANT_IDS)
def test_truncated_model_file_is_a_clear_error(tmp_path, model_type, writer):
    synth = write_synthetic_model(tmp_path, model_type, **writer)
    data = synth.path.read_bytes()
    synth.path.write_bytes(data[: len(data) // 2])
    with pytest.raises(BodyModelError, match="truncated or corrupt") as info:
        load_body_model(BodyModelConfig(model_type, synth.path))
    assert str(synth.path) in str(info.value)
    synth.path.write_bytes(b"")
    with pytest.raises(BodyModelError, match=str(synth.path)):
        load_body_model(BodyModelConfig(model_type, synth.path))


def test_malformed_model_files_name_file_and_key(tmp_path):
    smpl = write_synthetic_model(tmp_path / "a", "smpl", fmt="npz")
    with pytest.raises(BodyModelError, match=r"J_regressor.*\(24 joints; a smplh model has 52\)"):
        load_body_model(BodyModelConfig("smplh", smpl.path))
    arrays = dict(np.load(smpl.path))
    del arrays["weights"]
    np.savez(smpl.path, **arrays)
    with pytest.raises(BodyModelError, match=r"SMPL_NEUTRAL\.npz: not a smpl model file: missing weights"):
        load_body_model(BodyModelConfig("smpl", smpl.path))
    smplx = write_synthetic_model(tmp_path / "b", "smplx")
    arrays = dict(np.load(smplx.path))
    arrays["kintree_table"][0, 23] = 12
    np.savez(smplx.path, **arrays)
    with pytest.raises(BodyModelError, match="joint 23 has parent 12, expected 15"):
        load_body_model(BodyModelConfig("smplx", smplx.path))
    other = tmp_path / "model.json"
    other.write_text("{}")
    with pytest.raises(BodyModelError, match="model.json: unsupported model file type"):
        load_body_model(BodyModelConfig("smpl", other))


def test_amass_smplh_keeps_ten_betas_and_refuses_more(tmp_path):
    synth = write_synthetic_model(tmp_path, "smplh", layout="amass", gender="male")
    assert synth.arrays["shapedirs"].shape[-1] == 16
    with pytest.raises(BodyModelError, match="exposes only 10 betas.*num_betas=16"):
        load_body_model(BodyModelConfig("smplh", tmp_path, gender="male", num_betas=16))
    with pytest.raises(BodyModelError, match="use_pca=False"):
        load_body_model(BodyModelConfig("smplh", tmp_path, gender="male", use_pca=True))
    model = load_body_model(BodyModelConfig("smplh", tmp_path, gender="male"))
    go, body = zero_pose("smplh", 2)
    with pytest.raises(BodyModelError, match=r"betas\[\.\.\., :10\]"):
        joints_from_pose(model, go, body, np.zeros(16))


def test_inputs_that_do_not_fit_the_model_are_refused(tmp_path):
    model, _ = load(tmp_path, "smpl")
    go, body = zero_pose("smpl", 4)
    with pytest.raises(BodyModelError, match=r"body_pose must be \(T, 69\)"):
        joints_from_pose(model, go, np.zeros((4, 63)))
    with pytest.raises(BodyModelError, match="transl has 3 frames"):
        joints_from_pose(model, go, body, transl=np.zeros((3, 3)))
    with pytest.raises(BodyModelError, match="left_hand_pose was given but a smpl model"):
        joints_from_pose(model, go, body, left_hand_pose=np.zeros((4, 45)))
    body[1, 5] = np.nan
    with pytest.raises(BodyModelError, match="body_pose contains NaN"):
        joints_from_pose(model, go, body)
    with pytest.raises(BodyModelError, match="model_type must be one of"):
        BodyModelConfig("mano", tmp_path)


# -- default rest skeleton -----------------------------------------------------------------------

LEFT_RIGHT = [(1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23)]


def bone(offsets, joint):
    return float(np.linalg.norm(offsets[joint]))


def test_default_rest_skeleton_has_plausible_bones():
    offsets = default_rest_offsets()
    assert offsets.shape == (24, 3) and np.isfinite(offsets).all()
    names = SMPL24_JOINT_NAMES.index
    femur, tibia = bone(offsets, names("left_knee")), bone(offsets, names("left_ankle"))
    humerus, radius = bone(offsets, names("left_elbow")), bone(offsets, names("left_wrist"))
    assert 0.35 <= femur <= 0.50
    assert 0.35 <= tibia <= 0.50
    assert 0.25 <= humerus <= 0.36
    assert 0.20 <= radius <= 0.30
    assert 0.08 <= bone(offsets, names("left_foot")) <= 0.20
    assert all(bone(offsets, j) > 0.02 for j in range(1, 24))  # no collapsed bones


def test_default_rest_skeleton_height_and_axes():
    stature = 1.70
    joints = default_rest_joints()
    assert joints.min(axis=0)[1] >= 0.0  # standing on the floor y = 0
    estimated = joints[SMPL24_JOINT_NAMES.index("head"), 1] + WINTER_HEAD_JOINT_TO_VERTEX * stature
    assert abs(estimated - stature) <= 0.05 * stature
    assert 0.85 * stature <= joints[:, 1].max() - joints[:, 1].min() <= 0.95 * stature
    n = SMPL24_JOINT_NAMES.index
    # y up: head > neck > pelvis > knee > ankle
    ys = [joints[n(k), 1] for k in ("head", "neck", "pelvis", "left_knee", "left_ankle")]
    assert ys == sorted(ys, reverse=True)
    assert joints[n("left_hip"), 0] > 0 > joints[n("right_hip"), 0]  # +x is the body's left
    assert joints[n("left_foot"), 2] > joints[n("left_ankle"), 2]  # +z forward: toes ahead
    # T-pose: the left arm lies along +x at shoulder height
    arm = joints[[n("left_shoulder"), n("left_elbow"), n("left_wrist"), n("left_hand")]]
    assert np.all(np.diff(arm[:, 0]) > 0) and np.ptp(arm[:, 1]) < 1e-9
    np.testing.assert_allclose(default_rest_offsets(stature=1.85), default_rest_offsets() * 1.85 / 1.70)


def test_default_rest_skeleton_is_left_right_symmetric():
    offsets = default_rest_offsets()
    mirror = np.array([-1.0, 1.0, 1.0])
    for left, right in LEFT_RIGHT:
        assert SMPL24_JOINT_NAMES[left].startswith("left_")
        assert SMPL24_JOINT_NAMES[right] == SMPL24_JOINT_NAMES[left].replace("left_", "right_")
        np.testing.assert_allclose(offsets[left], offsets[right] * mirror, atol=1e-12)
    centre = [j for j in range(24) if not any(j in pair for pair in LEFT_RIGHT)]
    np.testing.assert_allclose(offsets[centre, 0], 0.0, atol=1e-12)


def test_default_rest_provenance_and_arguments():
    assert DEFAULT_REST_PROVENANCE == ("default rest skeleton (Winter 2009 segment ratios, stature 1.70 m), "
                                       "no body model")
    assert default_rest_provenance() == DEFAULT_REST_PROVENANCE
    assert "stature 1.85 m" in default_rest_provenance(1.85)
    with pytest.raises(ValueError, match="ntu25"):
        default_rest_offsets("ntu25")
    with pytest.raises(ValueError, match="stature"):
        default_rest_offsets(stature=170)
