"""AMASS .npz reader and synthetic writer: layouts, frame rates, gender encodings, malformed files,
joints from the default skeleton and from a (tiny synthetic) body model, the real samples."""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from synthetic_body_model import write_synthetic_model

from schemas.clip import FRAMES
from stages.geometry.kinematics import bone_lengths, forward_kinematics
from stages.geometry.rotations import axis_angle_to_matrix
from schemas.skeletons import SMPL_24, SMPLH_52, SMPLX_55, get_skeleton
from stages.body.models import (BodyModelConfig, default_rest_joints, default_rest_offsets, joints_from_pose,
                                load_body_model, rest_joints)
from stages.readers.amass import (AmassFormatError, NoMotionData, normalise_fps, peek_amass, read_amass_npz,
                                  split_poses)
from stages.readers.errors import ReaderError
from stages.synth.amass_writer import (PLAN, amass_poses_from_motion, synth_amass, write_amass_npz,
                                       write_npz_deterministic, write_shape_npz)

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
SAMPLES = SHARED / "samples" / "amass"
WIDTH = {"smplh": 156, "smplx": 165}
JOINTS = {"smplh": 52, "smplx": 55}
TO_CANONICAL = np.array(FRAMES["z_up"])[:3, :3]


def _need(*paths: Path) -> None:
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} is absent (../shared)")


def random_motion(layout: str, frames: int = 20, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"poses": rng.normal(scale=0.4, size=(frames, WIDTH[layout])),
            "trans": rng.normal(size=(frames, 3)) * 0.1 + [0.0, 0.0, 0.9],
            "betas": rng.normal(size=16), "dmpls": rng.normal(size=(frames, 8)) if layout == "smplh" else None}


def write_clip(path: Path, layout: str = "smplh", frames: int = 20, seed: int = 0, **kwargs) -> dict:
    m = random_motion(layout, frames, seed)
    kwargs.setdefault("gender", "female")
    kwargs.setdefault("fps", 120.0)
    write_amass_npz(path, m["poses"], m["trans"], m["betas"], layout=layout, dmpls=m["dmpls"], **kwargs)
    return m


def arrays_of(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


# -- pure helpers ---------------------------------------------------------------------------------
def test_normalise_fps_rounds_float32_rates_only():
    assert normalise_fps(120.00004577636719) == 120.0
    assert normalise_fps(59.9999885559082) == 60.0
    assert normalise_fps(250.0) == 250.0
    assert normalise_fps(29.97) == 29.97
    assert normalise_fps(100.002) == 100.002  # beyond the 1e-3 tolerance: kept


def test_split_poses_slices_follow_the_smplh_and_smplx_orders():
    h = split_poses(np.arange(2 * 156.0).reshape(2, 156), "smplh")
    assert list(h) == ["root", "body", "left_hand", "right_hand"]
    assert [v.shape[1] for v in h.values()] == [3, 63, 45, 45]
    assert h["left_hand"][0, 0] == 66 and h["right_hand"][0, 0] == 111
    x = split_poses(np.arange(2 * 165.0).reshape(2, 165), "smplx")
    assert [v.shape[1] for v in x.values()] == [3, 63, 3, 3, 3, 45, 45]
    assert (x["jaw"][0, 0], x["left_eye"][0, 0], x["right_eye"][0, 0], x["left_hand"][0, 0],
            x["right_hand"][0, 0]) == (66, 69, 72, 75, 120)
    with pytest.raises(ValueError, match="165"):
        split_poses(np.zeros((2, 156)), "smplx")
    with pytest.raises(ValueError, match="layout"):
        split_poses(np.zeros((2, 156)), "smpl")


# -- both layouts, encodings and spellings --------------------------------------------------------
@pytest.mark.parametrize("layout", ["smplh", "smplx"])
@pytest.mark.parametrize("as_bytes", [False, True], ids=["gender-str", "gender-bytes"])
@pytest.mark.parametrize("key", ["mocap_framerate", "mocap_frame_rate"])
def test_reads_both_layouts_spellings_and_gender_encodings(tmp_path, layout, as_bytes, key):
    rel = f"CMU/07/07_01_{'poses' if layout == 'smplh' else 'stageii'}.npz"
    path = tmp_path / rel
    m = write_clip(path, layout, frames=30, fps=59.9999885559082, gender="male", gender_as_bytes=as_bytes,
                   framerate_key=key)
    raw = arrays_of(path)
    assert raw["gender"].dtype.kind == ("S" if as_bytes else "U") and raw["gender"].ndim == 0
    assert key in raw and raw[key].dtype == np.float64 and raw[key].ndim == 0
    rec = read_amass_npz(path, rel=rel)
    J = JOINTS[layout]
    assert rec.clip_id == rel[:-4] and rec.source == "amass" and rec.frame == "z_up"
    assert rec.skeleton == ("smplh52" if layout == "smplh" else "smplx55")
    assert rec.fps == 60.0
    assert rec.joints.shape == (1, 30, J, 3) and rec.joints.dtype == np.float32
    assert rec.rotations.shape == (1, 30, J, 3, 3) and rec.rotations.dtype == np.float32
    np.testing.assert_array_equal(rec.root[0], m["trans"].astype(np.float32))
    aa = rec.channels["axis_angle"]
    assert aa.dtype == np.float64 and aa.shape == (1, 30, J, 3)
    np.testing.assert_array_equal(aa[0].reshape(30, -1), m["poses"])  # exact
    np.testing.assert_allclose(rec.rotations[0], axis_angle_to_matrix(m["poses"].reshape(30, J, 3)), atol=1e-6)
    assert rec.valid.all()
    meta = rec.source_meta
    assert (meta["dataset"], meta["subject"], meta["gender"]) == ("CMU", "07", "male")
    assert meta["gender_encoding"] == ("bytes" if as_bytes else "str")
    assert meta["mocap_framerate_raw"] == 59.9999885559082 and meta["framerate_key"] == key
    assert meta["model_type"] == layout and meta["betas"] == [float(b) for b in m["betas"]]
    if layout == "smplh":
        np.testing.assert_array_equal(rec.channels["dmpls"][0], m["dmpls"])
        assert meta["surface_model_type"] is None
    else:
        assert "dmpls" not in rec.channels and meta["surface_model_type"] == "smplx"
        assert meta["split_keys"] == ["root_orient", "pose_body", "pose_jaw", "pose_eye", "pose_hand"]
        assert meta["other_keys"] == ["mocap_time_length"]
    prov = rec.provenance
    assert prov["path"] == rel and prov["frame_range"] == [0, 30]
    assert prov["digest"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert any("rounded to 60" in n for n in prov["notes"])
    assert any("default rest skeleton" in n for n in prov["notes"])
    assert read_amass_npz(path, rel=rel, digest="d" * 64).provenance["digest"] == "d" * 64


def test_default_rel_and_short_paths(tmp_path):
    write_clip(tmp_path / "x_poses.npz")
    rec = read_amass_npz(tmp_path / "x_poses.npz")
    assert rec.clip_id == "x_poses" and rec.source_meta["dataset"] is None and rec.source_meta["subject"] is None
    rec = read_amass_npz(tmp_path / "x_poses.npz", rel="KIT/x_poses.npz")
    assert rec.source_meta["dataset"] == "KIT" and rec.source_meta["subject"] is None


def test_smplx_poses_rebuilt_from_split_keys_when_poses_is_absent(tmp_path):
    path = tmp_path / "a_stageii.npz"
    m = write_clip(path, "smplx")
    arrays = arrays_of(path)
    del arrays["poses"]
    write_npz_deterministic(path, arrays)
    rec = read_amass_npz(path)
    np.testing.assert_array_equal(rec.channels["axis_angle"][0].reshape(20, 165), m["poses"])


def test_markers_are_kept_with_nan_and_labels(tmp_path):
    path = tmp_path / "m_poses.npz"
    markers = np.random.default_rng(1).normal(size=(20, 4, 3))
    markers[3, 2] = np.nan
    write_clip(path, markers=markers, marker_labels=["LFHD", "RFHD", "CLAV", "STRN"])
    assert arrays_of(path)["marker_labels"].dtype.kind == "S"
    rec = read_amass_npz(path)
    assert rec.channels["markers"].shape == (1, 20, 12)
    np.testing.assert_array_equal(rec.channels["markers"][0].reshape(20, 4, 3), markers)  # NaN kept in place
    assert rec.source_meta["marker_labels"] == ["LFHD", "RFHD", "CLAV", "STRN"]
    assert rec.source_meta["markers_missing"] == 1 and rec.valid.all()


def test_peek_amass_tells_layout_and_gender_without_the_motion(tmp_path):
    write_clip(tmp_path / "h.npz", "smplh", gender="male", gender_as_bytes=True)
    write_clip(tmp_path / "x.npz", "smplx", gender="neutral")
    assert peek_amass(tmp_path / "h.npz") == ("smplh", "male")
    assert peek_amass(tmp_path / "x.npz") == ("smplx", "neutral")
    arrays = arrays_of(tmp_path / "x.npz")
    write_npz_deterministic(tmp_path / "split.npz", _edit(arrays, "poses", None))
    assert peek_amass(tmp_path / "split.npz") == ("smplx", "neutral")
    write_npz_deterministic(tmp_path / "w.npz", _edit(arrays, "poses", arrays["poses"][:, :72]))
    with pytest.raises(AmassFormatError, match="'poses'.*72 columns"):
        peek_amass(tmp_path / "w.npz")
    write_npz_deterministic(tmp_path / "g.npz", _edit(arrays, "gender", np.array("other")))
    with pytest.raises(AmassFormatError, match="'gender'"):
        peek_amass(tmp_path / "g.npz")
    write_shape_npz(tmp_path / "shape.npz", np.zeros(16), "female")
    with pytest.raises(NoMotionData, match="subject shape file"):
        peek_amass(tmp_path / "shape.npz")


# -- shape files and malformed files ------------------------------------------------------------
@pytest.mark.parametrize("as_bytes", [False, True])
def test_shape_file_is_no_motion_data(tmp_path, as_bytes):
    path = tmp_path / "CMU" / "01" / "shape.npz"
    write_shape_npz(path, np.zeros(16), "male", gender_as_bytes=as_bytes)
    with pytest.raises(NoMotionData, match="subject shape file, no poses") as err:
        read_amass_npz(path)
    assert str(path) in str(err.value) and isinstance(err.value, ReaderError)


def _edit(arrays: dict, key: str, value) -> dict:
    out = dict(arrays)
    if value is None:
        out.pop(key)
    else:
        out[key] = value
    return out


def _nan_at(a: np.ndarray, index) -> np.ndarray:
    a = a.copy()
    a[index] = np.nan
    return a


MALFORMED = {
    "missing poses": ("poses", lambda a: _edit(a, "poses", None), "missing"),
    "missing trans": ("trans", lambda a: _edit(a, "trans", None), "missing"),
    "missing betas": ("betas", lambda a: _edit(a, "betas", None), "missing"),
    "missing gender": ("gender", lambda a: _edit(a, "gender", None), "missing"),
    "missing framerate": ("mocap_framerate", lambda a: _edit(a, "mocap_framerate", None), "no frame rate"),
    "wrong width": ("poses", lambda a: _edit(a, "poses", a["poses"][:, :150]), "156"),
    "1-d poses": ("poses", lambda a: _edit(a, "poses", a["poses"][0]), "156"),
    "int poses": ("poses", lambda a: _edit(a, "poses", a["poses"].astype(np.int64)), "float"),
    "nan poses": ("poses", lambda a: _edit(a, "poses", _nan_at(a["poses"], (5, 7))), "NaN"),
    "nan trans": ("trans", lambda a: _edit(a, "trans", _nan_at(a["trans"], (2, 1))), "NaN"),
    "inf betas": ("betas", lambda a: _edit(a, "betas", a["betas"] * np.inf), "infinite"),
    "trans frames": ("trans", lambda a: _edit(a, "trans", a["trans"][:-1]), "shape"),
    "trans width": ("trans", lambda a: _edit(a, "trans", a["trans"][:, :2]), "shape"),
    "2-d betas": ("betas", lambda a: _edit(a, "betas", a["betas"][None]), "shape"),
    "empty betas": ("betas", lambda a: _edit(a, "betas", a["betas"][:0]), "empty"),
    "bad gender": ("gender", lambda a: _edit(a, "gender", np.array("robot")), "male, female"),
    "numeric gender": ("gender", lambda a: _edit(a, "gender", np.array(1.0)), "0-d string"),
    "gender array": ("gender", lambda a: _edit(a, "gender", np.array(["male"])), "0-d string"),
    "non-utf8 gender": ("gender", lambda a: _edit(a, "gender", np.array(b"\xff\xfe")), "UTF-8"),
    "zero framerate": ("mocap_framerate", lambda a: _edit(a, "mocap_framerate", np.array(0.0)), "positive"),
    "nan framerate": ("mocap_framerate", lambda a: _edit(a, "mocap_framerate", np.array(np.nan)), "positive"),
    "text framerate": ("mocap_framerate", lambda a: _edit(a, "mocap_framerate", np.array("120")), "number"),
    "two framerates disagree": ("mocap_frame_rate",
                                lambda a: _edit(a, "mocap_frame_rate", np.array(60.0)), "120"),
    "dmpls width": ("dmpls", lambda a: _edit(a, "dmpls", a["dmpls"][:, :6]), "shape"),
    "nan dmpls": ("dmpls", lambda a: _edit(a, "dmpls", _nan_at(a["dmpls"], (0, 0))), "NaN"),
    "surface type": ("surface_model_type", lambda a: _edit(a, "surface_model_type", np.array("smplx")), "smplh"),
    "markers frames": ("marker_data", lambda a: _edit(a, "marker_data", np.zeros((3, 2, 3))), "shape"),
    "markers inf": ("marker_data", lambda a: _edit(a, "marker_data", np.full((20, 2, 3), np.inf)), "infinite"),
    "labels count": ("marker_labels", lambda a: _edit(_edit(a, "marker_data", np.zeros((20, 2, 3))),
                                                      "marker_labels", np.array([b"A"])), "(2,)"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_smplh_file_names_the_key(tmp_path, case):
    key, edit, reason = MALFORMED[case]
    good = tmp_path / "good_poses.npz"
    write_clip(good)
    bad = tmp_path / "bad_poses.npz"
    write_npz_deterministic(bad, edit(arrays_of(good)))
    with pytest.raises(AmassFormatError) as err:
        read_amass_npz(bad)
    message = str(err.value)
    assert message.startswith(f"{bad}: ") and repr(key) in message and reason in message, message


MALFORMED_SMPLX = {
    "split disagrees": ("pose_hand", lambda a: _edit(a, "pose_hand", a["pose_hand"] + 0.01), "disagrees"),
    "split width": ("pose_eye", lambda a: _edit(a, "pose_eye", a["pose_eye"][:, :3]), "shape"),
    "surface says smplh": ("surface_model_type", lambda a: _edit(a, "surface_model_type", np.array("smplh")),
                           "165"),
    "incomplete split keys": ("poses", lambda a: _edit(_edit(a, "poses", None), "pose_eye", None), "pose_eye"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED_SMPLX))
def test_malformed_smplx_file_names_the_key(tmp_path, case):
    key, edit, reason = MALFORMED_SMPLX[case]
    good = tmp_path / "good_stageii.npz"
    write_clip(good, "smplx")
    bad = tmp_path / "bad_stageii.npz"
    write_npz_deterministic(bad, edit(arrays_of(good)))
    with pytest.raises(AmassFormatError) as err:
        read_amass_npz(bad)
    assert repr(key) in str(err.value) and reason in str(err.value), str(err.value)


def test_pickled_key_is_refused_by_name(tmp_path):
    good = tmp_path / "good_poses.npz"
    write_clip(good)
    arrays = arrays_of(good)
    arrays["betas"] = np.array([{"evil": 1}], dtype=object)
    bad = tmp_path / "bad_poses.npz"
    np.savez(bad, **arrays)  # object arrays need np.savez's pickling
    with pytest.raises(AmassFormatError, match=r"'betas'.*pickled"):
        read_amass_npz(bad)
    # an unread pickled key (a stage-ii file's marker metadata) is listed, not loaded
    arrays = arrays_of(good)
    arrays["marker_meta"] = np.array([{"a": 1}], dtype=object)
    np.savez(bad, **arrays)
    assert read_amass_npz(bad).source_meta["other_keys"] == ["marker_meta"]


def test_not_an_npz_archive(tmp_path):
    junk = tmp_path / "junk_poses.npz"
    junk.write_bytes(b"PK\x03\x04 this is not a zip")
    with pytest.raises(AmassFormatError, match="not a readable .npz"):
        read_amass_npz(junk)
    npy = tmp_path / "single.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros((3, 156)))
    with pytest.raises(AmassFormatError, match="single .npy"):
        read_amass_npz(npy)
    empty = tmp_path / "empty.npz"
    write_npz_deterministic(empty, {"other": np.zeros(2)})
    with pytest.raises(AmassFormatError, match="'poses'"):
        read_amass_npz(empty)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=3))
def test_damaged_files_raise_reader_errors_only(tmp_path_factory, cut, flips):
    folder = tmp_path_factory.mktemp("fuzz")
    good = folder / "good_poses.npz"
    write_clip(good, frames=6)
    data = bytearray(good.read_bytes())
    for where, xor in flips:
        data[int(where * (len(data) - 1))] ^= xor
    data = data[: max(1, int(cut * len(data)))] if cut < 1.0 else data
    bad = folder / "bad_poses.npz"
    bad.write_bytes(bytes(data))
    try:
        rec = read_amass_npz(bad)
    except ReaderError as exc:
        assert str(exc).startswith(f"{bad}: ")
    else:
        assert rec.joints.shape[1:] == (6, 52, 3) and np.isfinite(rec.joints).all()


# -- joints ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ["smplh", "smplx"])
def test_default_skeleton_joints_keep_bone_lengths_with_root_at_trans(tmp_path, layout):
    path = tmp_path / "a.npz"
    m = write_clip(path, layout, frames=25, seed=4)
    rec = read_amass_npz(path)
    skeleton = get_skeleton(rec.skeleton)
    lengths = bone_lengths(rec.joints[0].astype(np.float64), skeleton.parents)
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), atol=1e-5)
    rest = np.linalg.norm(default_rest_offsets(skeleton.id), axis=1)
    np.testing.assert_allclose(lengths[0, 1:], rest[1:], atol=1e-5)
    np.testing.assert_allclose(rec.joints[0, :, 0], m["trans"], atol=1e-6)


def test_z_up_conversion_matches_canonical_forward_kinematics(tmp_path):
    """A y-up SMPL-24 motion written by the synthetic writer reads back, once rotated to the
    canonical frame, as forward kinematics of the same body rotations on the same body."""
    rng = np.random.default_rng(7)
    frames = 40
    aa24 = rng.normal(scale=0.3, size=(frames, 24, 3))
    aa24[:, 0] = [0.0, 0.6, 0.0] + rng.normal(scale=0.1, size=(frames, 3))
    offsets24 = default_rest_offsets("smpl24")
    root = np.cumsum(rng.normal(scale=0.01, size=(frames, 3)), axis=0)
    canonical = forward_kinematics(axis_angle_to_matrix(aa24), offsets24, SMPL_24.parents, root)
    poses, trans = amass_poses_from_motion(aa24, canonical[:, 0], "smplh", 30.0, rng)
    assert trans[:, 2].mean() > 0.8  # z is up in AMASS's world
    path = tmp_path / "c_poses.npz"
    write_amass_npz(path, poses, trans, np.zeros(16), "male", 30.0)
    rec = read_amass_npz(path)
    back = rec.joints[0].astype(np.float64) @ TO_CANONICAL.T
    np.testing.assert_allclose(back[:, :22], canonical[:, :22], atol=1e-5)
    assert np.all(back[:, SMPLH_52.index("head"), 1] > back[:, 0, 1] - 0.2)


def test_default_rest_skeletons_for_smplh_and_smplx():
    body = default_rest_offsets("smpl24")[:22]
    for skeleton in (SMPLH_52, SMPLX_55):
        offsets = default_rest_offsets(skeleton.id)
        joints = default_rest_joints(skeleton.id)
        assert offsets.shape == (skeleton.num_joints, 3)
        np.testing.assert_array_equal(offsets[:22], body)
        mirror = np.array(skeleton.mirror)
        np.testing.assert_allclose(offsets[mirror], offsets * [-1.0, 1.0, 1.0], atol=1e-12)
        np.testing.assert_allclose(default_rest_offsets(skeleton.id, 1.85), offsets * 1.85 / 1.70)
        n = skeleton.index
        bones = np.linalg.norm(offsets[1:], axis=1)
        assert bones.min() > 0.01
        for finger in ("index", "middle", "ring", "pinky"):  # along +x beyond the left wrist, flat
            chain = joints[[n("left_wrist")] + [n(f"left_{finger}{k}") for k in (1, 2, 3)]]
            assert np.all(np.diff(chain[:, 0]) > 0) and np.ptp(chain[:, 1]) < 1e-9
        fingertips = joints[[n(f"left_{f}3") for f in ("index", "middle", "ring", "pinky", "thumb")]]
        reach = fingertips[:, 0] - joints[n("left_wrist"), 0]
        assert np.all(reach < 0.108 * 1.70) and reach.max() > 0.5 * 0.108 * 1.70  # within Winter's hand
        assert joints[n("left_thumb3"), 2] > joints[n("left_index3"), 2]  # thumb forward (palm down)
    joints = default_rest_joints("smplx55")
    n = SMPLX_55.index
    head = joints[n("head")]
    for name in ("jaw", "left_eye_smplhf", "right_eye_smplhf"):
        assert 0.0 < np.linalg.norm(joints[n(name)] - head) < 0.12
        assert joints[n(name), 2] > head[2]  # in front of the head joint
    assert joints[n("left_eye_smplhf"), 1] > head[1] > joints[n("jaw"), 1]
    with pytest.raises(ValueError, match="ntu25"):
        default_rest_offsets("ntu25")


def test_joints_from_a_synthetic_smplh_model(tmp_path):
    write_synthetic_model(tmp_path / "models", "smplh", gender="male", layout="amass")
    model = load_body_model(BodyModelConfig("smplh", tmp_path / "models", gender="male", num_betas=10,
                                            dtype="float64"))
    path = tmp_path / "CMU" / "01" / "01_01_poses.npz"
    m = write_clip(path, frames=12, seed=3, gender="male")
    rec = read_amass_npz(path, rel="CMU/01/01_01_poses.npz", body_model=model)
    p = m["poses"]
    expected = joints_from_pose(model, p[:, :3], p[:, 3:66], m["betas"][:10], m["trans"],
                                left_hand_pose=p[:, 66:111], right_hand_pose=p[:, 111:156])
    np.testing.assert_allclose(rec.joints[0], expected, atol=1e-5)
    # independent of that call: the root joint sits at trans + J0(betas), whatever the pose
    np.testing.assert_allclose(rec.joints[0, :, 0], m["trans"] + rest_joints(model, m["betas"][:10])[0], atol=1e-5)
    swapped = joints_from_pose(model, p[:, :3], p[:, 3:66], m["betas"][:10], m["trans"],
                               left_hand_pose=p[:, 111:156], right_hand_pose=p[:, 66:111])
    assert np.abs(rec.joints[0, :, 22:] - swapped[:, 22:]).max() > 1e-3  # the hands are not interchangeable
    notes = " ".join(rec.provenance["notes"])
    assert "model.npz" in notes and "truncated from 16 to the model's 10" in notes
    default = read_amass_npz(path)
    assert np.abs(default.joints - rec.joints).max() > 1e-2
    with pytest.raises(ReaderError, match="needs a smplx body model"):
        write_clip(tmp_path / "x_stageii.npz", "smplx")
        read_amass_npz(tmp_path / "x_stageii.npz", body_model=model)


def test_joints_from_a_synthetic_smplx_model(tmp_path):
    write_synthetic_model(tmp_path / "models", "smplx", gender="neutral")
    model = load_body_model(BodyModelConfig("smplx", tmp_path / "models", num_betas=10, dtype="float64"))
    path = tmp_path / "a_stageii.npz"
    m = write_clip(path, "smplx", frames=8, seed=5)
    rec = read_amass_npz(path, body_model=model)
    p = m["poses"]
    expected = joints_from_pose(model, p[:, :3], p[:, 3:66], m["betas"][:10], m["trans"], jaw_pose=p[:, 66:69],
                                leye_pose=p[:, 69:72], reye_pose=p[:, 72:75], left_hand_pose=p[:, 75:120],
                                right_hand_pose=p[:, 120:165])
    assert rec.joints.shape == (1, 8, 55, 3)
    np.testing.assert_allclose(rec.joints[0], expected, atol=1e-5)


# -- the real samples -----------------------------------------------------------------------------
@pytest.mark.parametrize("name,frames,raw_fps,encoding,gender,markers", [
    ("amass_sample.npz", 601, 120.0, "str", "male", 85),
    ("dmpl_sample.npz", 235, 120.00004577636719, "bytes", "female", 67),
])
def test_real_samples_load_with_the_default_skeleton(name, frames, raw_fps, encoding, gender, markers):
    path = SAMPLES / name
    _need(path)
    rec = read_amass_npz(path, rel=f"github_data/{name}")
    assert rec.joints.shape == (1, frames, 52, 3) and rec.skeleton == "smplh52" and rec.fps == 120.0
    meta = rec.source_meta
    assert (meta["mocap_framerate_raw"], meta["gender_encoding"], meta["gender"]) == (raw_fps, encoding, gender)
    assert meta["num_betas"] == 16 and meta["num_markers"] == markers and len(meta["marker_labels"]) == markers
    assert meta["markers_missing"] > 0  # the official samples have lost markers (NaN)
    assert rec.channels["dmpls"].shape == (1, frames, 8)
    assert rec.channels["markers"].shape == (1, frames, 3 * markers)
    lengths = bone_lengths(rec.joints[0].astype(np.float64), SMPLH_52.parents)
    assert np.ptp(lengths, axis=0).max() < 1e-5
    canonical = rec.joints[0] @ TO_CANONICAL.T
    head, pelvis = canonical[:, SMPLH_52.index("head")], canonical[:, 0]
    assert np.all(head[:, 1] > pelvis[:, 1] + 0.3)  # z-up world: the head is above the pelvis
    feet = canonical[:, [SMPLH_52.index("left_foot"), SMPLH_52.index("right_foot")], 1]
    assert abs(float(feet.min())) < 0.1  # trans ~ pelvis: the default skeleton's feet reach the floor


# -- the synthetic writer -------------------------------------------------------------------------
def _tree_digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*.npz"))}


def test_synth_amass_is_byte_deterministic_whatever_the_clock(tmp_path, monkeypatch):
    first = synth_amass(tmp_path / "a", 6, seed=11)
    monkeypatch.setattr(zipfile.time, "time", lambda: 2.0e9)  # a writer stamping the clock would differ
    second = synth_amass(tmp_path / "b", 6, seed=11)
    assert _tree_digests(Path(first["folder"])) == _tree_digests(Path(second["folder"]))
    assert first["clips"] == second["clips"]
    other = synth_amass(tmp_path / "c", 6, seed=12)
    assert _tree_digests(Path(other["folder"])) != _tree_digests(Path(first["folder"]))


def test_synth_amass_covers_the_release_variants_and_reads_back(tmp_path):
    out = synth_amass(tmp_path, len(PLAN) + 2, seed=0)
    folder = Path(out["folder"])
    assert folder == tmp_path / "amass"
    clips = out["clips"]
    assert [c["rel"] for c in clips] == sorted(c["rel"] for c in clips) and len(clips) == len(PLAN) + 2
    assert len({c["rel"] for c in clips}) == len(clips)
    assert {120.0, 100.0, 60.0, 250.0, 120.00004577636719, 59.9999885559082} <= {c["fps"] for c in clips}
    assert {"CMU", "KIT", "Eyes_Japan_Dataset", "MPI_HDM05", "TotalCapture", "Transitions_mocap",
            "BioMotionLab_NTroje"} <= {c["dataset"] for c in clips}
    assert {c["layout"] for c in clips} == {"smplh", "smplx"}
    assert out["files"] == len(list(folder.rglob("*.npz"))) == len(clips) + out["shape_files"]
    seen = {"enc": set(), "key": set()}
    for c in clips:
        assert c["frames"] / c["fps"] >= 4.0
        assert c["rel"].endswith("_poses.npz" if c["layout"] == "smplh" else "_stageii.npz")
        rec = read_amass_npz(folder / c["rel"], rel=c["rel"])
        assert rec.frames == c["frames"] and rec.source_meta["mocap_framerate_raw"] == c["fps"]
        assert rec.fps == normalise_fps(c["fps"]) and rec.source_meta["dataset"] == c["dataset"]
        seen["enc"].add(rec.source_meta["gender_encoding"])
        seen["key"].add((c["layout"], rec.source_meta["framerate_key"]))
        canonical = rec.joints[0] @ TO_CANONICAL.T
        assert np.all(canonical[:, SMPLH_52.index("head"), 1] > canonical[:, 0, 1])  # standing up in y
        with pytest.raises(NoMotionData):
            read_amass_npz(folder / c["dataset"] / c["subject"] / "shape.npz")
    assert seen["enc"] == {"str", "bytes"}
    assert {k for _, k in seen["key"]} == {"mocap_framerate", "mocap_frame_rate"}
    # a stage-ii file replays its SMPL+H twin's motion at its own rate (same duration)
    twin_h, twin_x = arrays_of(folder / "KIT/3/walking_slow01_poses.npz"), arrays_of(folder /
                                                                                     "KIT/3/walking_slow01_stageii.npz")
    np.testing.assert_array_equal(twin_h["poses"][:, :66], twin_x["poses"][:, :66])
    cmu_h = next(c for c in clips if c["rel"] == "CMU/01/01_01_poses.npz")
    cmu_x = next(c for c in clips if c["rel"] == "CMU/01/01_01_stageii.npz")
    assert (cmu_h["fps"], cmu_x["fps"]) == (120.0, 60.0)
    assert abs(cmu_h["frames"] / 120.0 - cmu_x["frames"] / 60.0) < 1 / 60.0


def test_writer_keys_and_dtypes_match_the_release(tmp_path):
    h = tmp_path / "h_poses.npz"
    write_clip(h, gender_as_bytes=True, fps=120.00004577636719)
    a = arrays_of(h)
    assert list(a) == ["poses", "gender", "mocap_framerate", "betas", "dmpls", "trans"]
    assert a["gender"].dtype == np.dtype("S6") and a["mocap_framerate"].dtype == np.float64
    assert all(a[k].dtype == np.float64 for k in ("poses", "betas", "dmpls", "trans"))
    x = tmp_path / "x_stageii.npz"
    write_clip(x, "smplx")
    a = arrays_of(x)
    assert {"mocap_frame_rate", "surface_model_type", "root_orient", "pose_body", "pose_hand", "pose_jaw",
            "pose_eye"} <= set(a) and "mocap_framerate" not in a
    assert str(a["surface_model_type"]) == "smplx" and a["pose_eye"].shape == (20, 6)
    with zipfile.ZipFile(x) as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_STORED}
    with pytest.raises(ValueError, match="gender"):
        write_amass_npz(tmp_path / "g.npz", np.zeros((2, 156)), np.zeros((2, 3)), np.zeros(16), "robot", 30.0)
    with pytest.raises(ValueError, match="165"):
        write_amass_npz(tmp_path / "w.npz", np.zeros((2, 156)), np.zeros((2, 3)), np.zeros(16), "male", 30.0,
                        layout="smplx")
