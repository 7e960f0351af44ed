"""ExPose reader (stages/readers/expose.py): names, one detection, grouping, h5 layout, gaps, fuzz."""

from __future__ import annotations

import io
import os
import random
import tempfile
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.codec import decode, encode
from stages.geometry.rotations import axis_angle_to_matrix
from stages.readers import expose as ex
from stages.synth.expose_writer import params_arrays, write_detection, write_dsag_h5

SAMPLE = "S001C003P001R001A058"


def _rotations(rng: np.random.Generator, n: int = 52) -> np.ndarray:
    return axis_angle_to_matrix(rng.normal(scale=0.8, size=(n, 3))).astype(np.float32)


def _arrays(rng: np.random.Generator, rot: np.ndarray | None = None) -> dict[str, np.ndarray]:
    rot = _rotations(rng) if rot is None else rot
    joints = rng.normal(size=(22, 3))
    return params_arrays("", global_orient=rot[0], body_pose=rot[1:22], left_hand_pose=rot[22:37],
                         right_hand_pose=rot[37:52], betas=rng.normal(size=10), center=rng.uniform(0, 1000, 2),
                         transl=rng.normal(size=3) + [0, 0, 3], joints=joints)


def _write(folder, frame: int, k: int, arrays: dict) -> str:
    return os.path.join(folder, write_detection(folder, f"{SAMPLE}_{frame:05d}", k, arrays))


def _npz(path, **arrays) -> str:
    np.savez_compressed(path, **arrays)
    return str(path)


# -- names --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, want", [
    (f"{SAMPLE}_00012", (SAMPLE, 12, None)), (f"{SAMPLE}_00012_007", (SAMPLE, 12, 7)),
    (f"{SAMPLE}_12.png", (SAMPLE, 12, None)), (f"a/b/{SAMPLE}_00012_001_params.npz", (SAMPLE, 12, 1)),
    ("P01G01R01F0000T0071A0201_00004", ("P01G01R01F0000T0071A0201", 4, None))])
def test_parse_names(name, want):
    assert ex.parse_detection_name(name) == want
    assert ex.parse_image_stem(name) == want[:2]


@pytest.mark.parametrize("bad", ["", SAMPLE, f"{SAMPLE}_", f"{SAMPLE}_x12", f"{SAMPLE}_00012_001_002",
                                 f"_{12:05d}", f"{SAMPLE}-00012", f"{SAMPLE}_00012.gif"])
def test_bad_names_are_clear_errors(bad):
    with pytest.raises(ex.ExposeNameError, match="malformed ExPose name") as info:
        ex.parse_image_stem(bad)
    assert str(info.value).startswith(f"{bad}: ")


# -- one detection ----------------------------------------------------------------------------------
def test_read_detection_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    arrays = _arrays(rng)
    path = _write(tmp_path, 12, 3, arrays)
    d = ex.read_detection(path, rel="x/y.npz")
    assert (d["sample"], d["frame_id"], d["detection"], d["source"]) == (SAMPLE, 12, 3, "x/y.npz")
    assert d["fname"] == f"{SAMPLE}_00012_003" and d["pose_format"] == "matrix"
    rot = np.concatenate([arrays[k].reshape(-1, 3, 3) for k, _n, _i in ex.POSE_KEYS])
    np.testing.assert_array_equal(d["rotations"], rot)
    np.testing.assert_array_equal(d["betas"], arrays["betas"])
    np.testing.assert_array_equal(d["center_px"], arrays["center"])
    np.testing.assert_allclose(d["joints_cam"], arrays["joints"][0] + arrays["transl"], rtol=1e-6)
    assert d["rotations"].dtype == np.float32 and d["rotations"].shape == (52, 3, 3)


def test_axis_angle_variant_and_optional_camera(tmp_path):
    rng = np.random.default_rng(1)
    aa = rng.normal(scale=0.7, size=(52, 3))
    path = _npz(tmp_path / f"{SAMPLE}_00004_000_params.npz", global_orient=aa[0].astype(np.float32),
                body_pose=aa[1:22].reshape(63).astype(np.float32), left_hand_pose=aa[22:37].reshape(45),
                right_hand_pose=aa[37:52].reshape(1, 45), betas=np.zeros((1, 10), np.float32))
    d = ex.read_detection(path)
    assert d["pose_format"] == "axis_angle" and d["frame_id"] == 4
    np.testing.assert_allclose(d["rotations"], axis_angle_to_matrix(aa), atol=1e-6)
    assert np.isnan(d["center_px"]).all() and np.isnan(d["transl"]).all() and np.isnan(d["joints_cam"]).all()


def _detection_error(tmp_path, cls, match, **changes):
    arrays = _arrays(np.random.default_rng(2))
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    path = _npz(tmp_path / f"{SAMPLE}_00008_001_params.npz", **{**arrays, "fname": np.array(f"{SAMPLE}_00008_001")})
    with pytest.raises(cls, match=match) as info:
        ex.read_detection(path)
    assert f"{SAMPLE}_00008_001_params.npz" in str(info.value)
    return str(info.value)


def test_missing_key(tmp_path):
    msg = _detection_error(tmp_path, ex.ExposeKeyError, "missing key 'left_hand_pose'", left_hand_pose=None)
    assert "body_pose" in msg  # lists what the file has
    _detection_error(tmp_path, ex.ExposeKeyError, "missing key 'betas'", betas=None)


def test_wrong_shapes_and_dtypes(tmp_path):
    eye = np.eye(3, dtype=np.float32)
    _detection_error(tmp_path, ex.ExposeShapeError, r"'body_pose' has shape \(20, 3, 3\)",
                     body_pose=np.tile(eye, (20, 1, 1)))
    _detection_error(tmp_path, ex.ExposeShapeError, r"'betas' has shape \(11,\)", betas=np.zeros(11, np.float32))
    _detection_error(tmp_path, ex.ExposeShapeError, "'right_hand_pose' has dtype <U1, expected a numeric",
                     right_hand_pose=np.array(["a"] * 135).reshape(15, 3, 3))
    _detection_error(tmp_path, ex.ExposeShapeError, "'joints' has shape", joints=np.zeros((4, 2), np.float32))


def test_nan_pose_and_non_rotation(tmp_path):
    rot = np.tile(np.eye(3, dtype=np.float32), (15, 1, 1))
    nan = rot.copy()
    nan[6, 1, 1] = np.nan
    _detection_error(tmp_path, ex.ExposeValueError, "'left_hand_pose' joint 6 is not finite", left_hand_pose=nan)
    scaled = rot.copy()
    scaled[2] *= 1.1
    _detection_error(tmp_path, ex.ExposeRotationError, r"'right_hand_pose' \[2\] is not a rotation",
                     right_hand_pose=scaled)
    reflected = np.diag([1.0, 1.0, -1.0]).astype(np.float32)[None]
    _detection_error(tmp_path, ex.ExposeRotationError, r"'global_orient' \[0\].*det = -1", global_orient=reflected)
    _detection_error(tmp_path, ex.ExposeValueError, "'transl' is not finite", transl=np.array([0, np.inf, 1.0]))


def test_fname_must_match_file_name(tmp_path):
    arrays = {**_arrays(np.random.default_rng(3)), "fname": np.array(f"{SAMPLE}_00009_001")}
    path = _npz(tmp_path / f"{SAMPLE}_00008_001_params.npz", **arrays)
    with pytest.raises(ex.ExposeNameError, match="does not match the file name"):
        ex.read_detection(path)


def test_unreadable_files(tmp_path):
    (tmp_path / "a_params.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ex.ExposeFormatError, match="a_params.npz: not a readable .npz"):
        ex.read_detection(tmp_path / "a_params.npz")
    pickled = _npz(tmp_path / f"{SAMPLE}_00000_000_params.npz", **{**_arrays(np.random.default_rng(4)),
                                                                      "betas": np.array([object()] * 10)})
    with pytest.raises(ex.ExposeFormatError, match="'betas': object"):
        ex.read_detection(pickled)
    with pytest.raises(ex.ExposeFormatError, match="no such file"):
        ex.read_detection(tmp_path / "missing_params.npz")


# -- grouping -----------------------------------------------------------------------------------------
def _sample_folder(tmp_path, frames_slots: list[tuple[int, int]], seed: int = 5) -> tuple[str, list[str]]:
    """Detections (frame, persons) with a running k, under tmp/expose/<SAMPLE>/."""
    rng = np.random.default_rng(seed)
    folder = tmp_path / "expose" / SAMPLE
    paths, k = [], 0
    for frame, persons in frames_slots:
        for _ in range(persons):
            paths.append(_write(folder, frame, k, _arrays(rng)))
            k += 1
    return str(folder), paths


def test_group_sorts_by_frame_and_keeps_two(tmp_path):
    folder, paths = _sample_folder(tmp_path, [(0, 1), (4, 2), (8, 3), (16, 2)])
    dets = [ex.read_detection(p, rel=os.path.relpath(p, tmp_path)) for p in paths]
    shuffled = dets[:]
    random.Random(0).shuffle(shuffled)
    s = ex.group_detections(shuffled)
    np.testing.assert_array_equal(s.frame_ids, [0, 4, 8, 16])
    np.testing.assert_array_equal(s.present, [[True, False], [True, True], [True, True], [True, True]])
    # slots follow the detection index (score order), not the listing order
    np.testing.assert_array_equal(s.rotations[1, 0], dets[1]["rotations"])
    np.testing.assert_array_equal(s.rotations[1, 1], dets[2]["rotations"])
    np.testing.assert_array_equal(s.rotations[2, 1], dets[4]["rotations"])
    assert np.isnan(s.rotations[0, 1]).all() and np.isnan(s.betas[0, 1]).all()
    assert len(s.notes) == 1 and "frame 8: 3 detections" in s.notes[0] and "_00008_005" in s.notes[0]
    assert s.source_files == sorted(d["source"] for d in dets) and len(s.source_files) == 8
    same = ex.read_sample_folder(folder, tmp_path)
    for key in ("frame_ids", "rotations", "present", "betas", "joints_cam"):
        np.testing.assert_array_equal(getattr(same, key), getattr(s, key))
    assert same.source_files == s.source_files


def test_group_errors(tmp_path):
    _folder, paths = _sample_folder(tmp_path, [(0, 2)])
    d = ex.read_detection(paths[0])
    with pytest.raises(ex.ExposeDuplicateError, match="frame 0 detection 0 occurs twice"):
        ex.group_detections([d, {**d, "source": "other"}])
    with pytest.raises(ex.ExposeError, match="several samples"):
        ex.group_detections([d, {**d, "sample": "S002C003P001R001A058"}])
    with pytest.raises(ex.ExposeError, match="no detections"):
        ex.group_detections([])


def test_folder_must_hold_its_sample(tmp_path):
    _folder, paths = _sample_folder(tmp_path, [(0, 1)])
    other = tmp_path / "expose" / "S009C003P001R001A001"
    os.renames(os.path.dirname(paths[0]), other / os.path.basename(os.path.dirname(paths[0])))
    with pytest.raises(ex.ExposeNameError, match="in the folder of 'S009C003P001R001A001'"):
        ex.read_sample_folder(other)


def test_record_round_trip_through_the_engine_codec(tmp_path):
    folder, _ = _sample_folder(tmp_path, [(0, 2), (4, 1)])
    s = ex.read_sample_folder(folder, tmp_path)
    data, codec = encode(s.to_record())
    assert codec == "npz"
    back = ex.ExposeSample.from_record(decode(data))
    for key in ("frame_ids", "rotations", "present", "betas", "center_px", "transl", "joints_cam"):
        np.testing.assert_array_equal(getattr(back, key), getattr(s, key))
    assert (back.sample, back.source_files, back.layout, back.notes) == (s.sample, s.source_files, "npz", [])
    bad = s.to_record()
    bad["present"] = bad["present"][:1]
    with pytest.raises(Exception, match="present"):
        ex.ExposeSample.from_record(bad)


def test_the_stages_schema_is_the_readers():
    """One ``expose_sample`` schema: the ``*_expose*`` stages declare the one ``from_record`` checks,
    and its shapes are the reader's constants (10 betas, not any count)."""
    from schemas.xpose import EXPOSE_SAMPLE
    from stages.datasets import expose

    assert ex.EXPOSE_SAMPLE is EXPOSE_SAMPLE is expose.DATASET.record
    assert all(st.output is EXPOSE_SAMPLE for st in expose.DATASET.stages)
    assert (EXPOSE_SAMPLE.name, EXPOSE_SAMPLE.version) == ("expose_sample", "1")
    assert EXPOSE_SAMPLE.fields["betas"].shape == ("F", ex.MAX_PERSONS, ex.NUM_BETAS)
    assert EXPOSE_SAMPLE.fields["rotations"].shape == ("F", ex.MAX_PERSONS, ex.NUM_JOINTS, 3, 3)


# -- h5 -------------------------------------------------------------------------------------------------
def _h5(path, names, rng, absent=(), nan_global=(), tweak=None):
    F = len(names)
    rot = _rotations(rng, F * 2 * 52).reshape(F, 2, 52, 3, 3)
    betas = rng.normal(size=(F, 2, 10)).astype(np.float32)
    for r, s in absent:
        rot[r, s] = 0.0
        betas[r, s] = 0.0
    for r, s in nan_global:
        rot[r, s, 0] = np.nan
    if tweak:
        tweak(rot, betas)
    write_dsag_h5(path, names, rot[:, :, 0], rot[:, :, 1:22], rot[:, :, 22:37], rot[:, :, 37:52], betas)
    return rot, betas


def test_h5_groups_sorts_and_marks_absent(tmp_path):
    names = [f"{SAMPLE}_00008.png", "S002C002P001R002A001_00004.png", f"{SAMPLE}_00000.png",
             "S002C002P001R002A001_00000.png", f"{SAMPLE}_00004.png", f"{SAMPLE}_00012.png"]
    rot, betas = _h5(tmp_path / "c.h5", names, np.random.default_rng(6), absent=[(0, 1), (3, 1), (5, 0), (5, 1)],
                     nan_global=[(2, 1)])
    out = ex.read_expose_h5(tmp_path / "c.h5", rel="expose_h5/c.h5")
    assert sorted(out) == ["S001C003P001R001A058", "S002C002P001R002A001"]
    a = out[SAMPLE]
    np.testing.assert_array_equal(a.frame_ids, [0, 4, 8])  # frame 12 had nobody
    np.testing.assert_array_equal(a.present, [[True, False], [True, True], [True, False]])
    np.testing.assert_array_equal(a.rotations[0, 0], rot[2, 0])
    np.testing.assert_array_equal(a.rotations[2, 0], rot[0, 0])
    np.testing.assert_array_equal(a.betas[1], betas[4])
    assert np.isnan(a.rotations[0, 1]).all() and np.isnan(a.center_px).all() and np.isnan(a.joints_cam).all()
    assert a.layout == "h5" and a.source_files == ["expose_h5/c.h5"]
    assert any("frame 12: no person" in n for n in a.notes)
    b = out["S002C002P001R002A001"]
    np.testing.assert_array_equal(b.frame_ids, [0, 4])
    np.testing.assert_array_equal(b.present, [[True, False], [True, True]])


def test_h5_errors(tmp_path):
    rng = np.random.default_rng(7)
    _h5(tmp_path / "dup.h5", [f"{SAMPLE}_00004.png", f"{SAMPLE}_00004.jpg"], rng)
    with pytest.raises(ex.ExposeDuplicateError, match=f"dup.h5: sample {SAMPLE} frame 4 occurs twice"):
        ex.read_expose_h5(tmp_path / "dup.h5")

    def nan_body(rot, betas):
        rot[1, 0, 7, 2, 2] = np.nan

    _h5(tmp_path / "nan.h5", [f"{SAMPLE}_00000.png", f"{SAMPLE}_00004.png"], rng, tweak=nan_body)
    with pytest.raises(ex.ExposeValueError, match=rf"nan.h5: row 1 \({SAMPLE}_00004.png\) slot 0: dsag52 joint 7"):
        ex.read_expose_h5(tmp_path / "nan.h5")

    def skew(rot, betas):
        rot[0, 1, 30] *= 0.5

    _h5(tmp_path / "skew.h5", [f"{SAMPLE}_00000.png"], rng, tweak=skew)
    with pytest.raises(ex.ExposeRotationError, match="skew.h5: row 0 .* slot 1: dsag52 joint 30 is not a rotation"):
        ex.read_expose_h5(tmp_path / "skew.h5")
    _h5(tmp_path / "name.h5", ["S001-0004.png"], rng)
    with pytest.raises(ex.ExposeNameError, match="name.h5: row 0"):
        ex.read_expose_h5(tmp_path / "name.h5")
    import h5py

    with h5py.File(tmp_path / "key.h5", "w") as f:
        f.create_dataset("betas", data=np.zeros((1, 2, 10)))
    with pytest.raises(ex.ExposeKeyError, match="key.h5: missing key.*global_orient"):
        ex.read_expose_h5(tmp_path / "key.h5")
    with h5py.File(tmp_path / "shape.h5", "w") as f:
        for k in ex.H5_KEYS[:-1]:
            f.create_dataset(k, data=np.zeros((1, 2, 3)))
        f.create_dataset("file_names", data=np.array([b"x_1.png"]))
    with pytest.raises(ex.ExposeShapeError, match="shape.h5: key 'global_orient' has shape"):
        ex.read_expose_h5(tmp_path / "shape.h5")
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n garbage")
    with pytest.raises(ex.ExposeFormatError, match="junk.h5: not a readable h5"):
        ex.read_expose_h5(tmp_path / "junk.h5")


def test_merge_samples(tmp_path):
    names = [f"{SAMPLE}_00000.png", f"{SAMPLE}_00004.png"]
    _h5(tmp_path / "a.h5", names[:1], np.random.default_rng(8))
    _h5(tmp_path / "b.h5", names[1:], np.random.default_rng(9))
    a, b = ex.read_expose_h5(tmp_path / "a.h5")[SAMPLE], ex.read_expose_h5(tmp_path / "b.h5")[SAMPLE]
    m = ex.merge_samples([b, a])
    np.testing.assert_array_equal(m.frame_ids, [0, 4])
    np.testing.assert_array_equal(m.rotations[0], a.rotations[0])
    assert len(m.source_files) == 2
    with pytest.raises(ex.ExposeDuplicateError, match="frame 0 occurs in two pieces"):
        ex.merge_samples([a, a])


# -- gaps ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ids, stride, want", [
    ([0, 4, 8, 12], 4, []), ([0, 4, 16, 20, 32], 4, [(8, 12), (24, 28)]), ([8, 12], 4, [(0, 4)]),
    ([0, 1, 3], 1, [(2, 2)]), ([], 4, [])])
def test_frame_gaps(ids, stride, want):
    assert ex.frame_gaps(np.array(ids, np.int64), stride) == want


def test_frame_gaps_errors():
    with pytest.raises(ex.ExposeValueError, match="frame id 6 is not a multiple of the stride 4"):
        ex.frame_gaps(np.array([0, 4, 6]), 4)
    with pytest.raises(ValueError, match="stride must be a positive integer"):
        ex.frame_gaps(np.array([0]), 0)


# -- fuzz ---------------------------------------------------------------------------------------------
def _valid_npz_bytes() -> bytes:
    buf = io.BytesIO()
    arrays = _arrays(np.random.default_rng(10))
    del arrays["vertices"]  # keep the file small so corruptions hit the members that are read
    np.savez_compressed(buf, **{**arrays, "fname": np.array(f"{SAMPLE}_00000_000")})
    return buf.getvalue()


_VALID = _valid_npz_bytes()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(_VALID) - 1), st.integers(0, 255)), min_size=1, max_size=6),
       st.one_of(st.none(), st.integers(0, len(_VALID))))
def test_fuzz_read_detection_only_raises_its_own_errors(edits, cut):
    data = bytearray(_VALID)
    for pos, value in edits:
        data[pos] = value
    if cut is not None:
        data = data[:cut]
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"{SAMPLE}_00000_000_params.npz")
        with open(path, "wb") as f:
            f.write(bytes(data))
        try:
            d = ex.read_detection(path)
        except ex.ExposeError as e:
            assert path in str(e)
        else:
            assert d["rotations"].shape == (52, 3, 3) and np.isfinite(d["rotations"]).all()


def test_fuzz_base_is_valid_and_member_header_lies_are_caught(tmp_path):
    path = tmp_path / f"{SAMPLE}_00000_000_params.npz"
    path.write_bytes(_VALID)
    assert ex.read_detection(path)["frame_id"] == 0
    # a member whose npy header claims far more data than it holds: refused before allocation
    with zipfile.ZipFile(io.BytesIO(_VALID)) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    header = {"descr": "<f4", "fortran_order": False, "shape": (1 << 40, 3)}
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    members["betas.npy"] = buf.getvalue() + b"\0" * 40
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    path.write_bytes(out.getvalue())
    with pytest.raises(ex.ExposeFormatError, match="'betas': header says shape"):
        ex.read_detection(path)


@pytest.mark.parametrize("version", [(1, 0), (2, 0), None])
def test_npy_member_parser_matches_numpy(version):
    arrays = [np.array("S001C003P001R001A058_00000_000"), np.arange(10, dtype=">f8"),
              np.asfortranarray(np.arange(24, dtype=np.float32).reshape(2, 3, 4)), np.zeros((0, 3), np.int16),
              np.float32(3.5)]
    for arr in arrays:
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.asanyarray(arr), version=version)
        got = ex._parse_npy(buf.getvalue(), "m")
        want = np.load(io.BytesIO(buf.getvalue()), allow_pickle=False)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
