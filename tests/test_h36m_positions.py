"""Human3.6M D3_Positions / VideoPose3D readers, the Human3.6M writers and the synthetic set.

Real exp-map samples are read from ../shared/samples/h36m_expmap (tests that need them skip
when it is absent); everything else runs on files written here."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from schemas.clip import FRAMES
from schemas.skeletons import get_skeleton
from stages.body.mapping import map_clip
from stages.readers import h36m_positions as hp
from stages.readers.errors import ReaderError
from stages.readers.h36m import ACTIONS, parse_expmap_text, read_h36m_expmap
from stages.readers.h36m_positions import (H36MPositionsError, VideoPose3DPositions, d3_file_stem, parse_d3_name,
                                           parse_take, read_d3_positions, videopose3d_key)
from stages.readers.safe_pickle import UnsafePickleError
from stages.synth.h36m_writer import (CONSTANT_COLUMNS, ROOT_HEIGHT_MM, expmap_motion, expmap_text,
                                      internal_to_world_mm, synth_h36m, write_d3_positions_cdf, write_expmap_txt,
                                      write_videopose3d_npz)

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO.parent / "shared" / "samples" / "h36m_expmap"
D3 = "MyPoseFeatures/D3_Positions"


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared)")


def _positions_mm(n: int, seed: int = 0) -> np.ndarray:
    """A plausible (n, 32, 3) world pose track in mm: the synthetic walk through the writer's world."""
    from stages.readers.h36m import correct_fk

    rows = expmap_motion("walking", n, np.random.default_rng(seed))
    return internal_to_world_mm(correct_fk(rows)[0])


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("h36m_synth")
    summary = synth_h36m(root, n_clips=8, seed=5)
    return dict(summary, root=root)


# --- exp-map text writer ------------------------------------------------------------------------

@pytest.mark.parametrize("rel", ["S1/walking_1.txt", "S11/purchases_1.txt"])
def test_expmap_text_reproduces_real_file_bytes(rel):
    path = SAMPLES / rel
    _need(path)
    data = path.read_bytes()
    assert expmap_text(parse_expmap_text(data, rel)) == data


def test_expmap_text_format(tmp_path):
    rows = np.zeros((2, 99))
    rows[0, 0] = 12.65506368
    rows[1, 5] = -1e-9
    rows[1, 10] = -0.0
    text = expmap_text(rows).decode("ascii")
    lines = text.split("\n")
    assert lines[-1] == "" and len(lines) == 3 and "\r" not in text
    assert lines[0].split(",")[0] == "12.6550637" and lines[0].split(",")[1] == "0.0000000"
    assert lines[1].split(",")[5] == "-0.0000000" and lines[1].split(",")[10] == "-0.0000000"
    write_expmap_txt(tmp_path / "S9" / "eating_2.txt", rows)
    np.testing.assert_allclose(parse_expmap_text((tmp_path / "S9" / "eating_2.txt").read_bytes()), rows, atol=5e-8)
    with pytest.raises(ValueError):
        expmap_text(np.full((1, 99), np.nan))
    with pytest.raises(ValueError):
        expmap_text(np.zeros((3, 98)))


# --- names and subactions ---------------------------------------------------------------------

@pytest.mark.parametrize("subject, stem, action, subaction", [
    ("S1", "Walking 1", "walking", 1), ("S1", "Walking", "walking", 2), ("S1", "Eating 2", "eating", 1),
    ("S1", "Eating", "eating", 2), ("S1", "Sitting 2", "sitting", 2), ("S1", "TakingPhoto 1", "takingphoto", 1),
    ("S1", "Photo 1", "takingphoto", 1), ("S1", "WalkingDog", "walkingdog", 2),
    ("S5", "SittingDown", "sittingdown", 1), ("S5", "SittingDown 1", "sittingdown", 2),
    ("S5", "Discussion 3", "discussion", 2), ("S7", "WalkDog", "walkingdog", 2),
    ("S8", "WalkTogether 2", "walkingtogether", 2), ("S11", "Phoning 3", "phoning", 1),
    ("S11", "Phoning 2", "phoning", 2),
])
def test_take_names(subject, stem, action, subaction):
    meta = parse_take(subject, stem)
    assert meta == {"subject": subject, "action": action, "subaction": subaction, "file_action": stem}
    rel = f"{subject}/{D3}/{stem}.cdf"
    assert parse_d3_name(rel) == meta and parse_d3_name("/data/h36m/" + rel + ".mat") == meta


@pytest.mark.parametrize("rel, reason", [
    (f"S1/{D3}/Walking 3.cdf", "not one of S1's two walking files ('Walking 1' and 'Walking')"),
    (f"S1/{D3}/Walking 01.cdf", "not '<Action>'"),
    (f"S1/{D3}/Jogging.cdf", "not '<Action>'"),
    (f"S1/{D3}/_ALL 1.cdf", "not '<Action>'"),
    (f"S1/{D3}/WalkingTogether.cdf", "not '<Action>'"),
    (f"S2/{D3}/Walking.cdf", "no official sequence table"),
    ("S1/Walking 1.cdf", "path is not"),
    (f"S1/{D3}/Walking 1.h5", "does not end in .cdf"),
])
def test_bad_names(rel, reason):
    with pytest.raises(H36MPositionsError, match="^" + rel.split("/")[0]) as info:
        parse_d3_name(rel)
    assert reason in str(info.value) and isinstance(info.value, ReaderError)


def test_official_names_invert_and_match_videopose3d():
    for subject in hp.TAKES:
        stems = [d3_file_stem(subject, a, k) for a in ACTIONS for k in (1, 2)]
        assert len(set(stems)) == 30
        for a in ACTIONS:
            for k in (1, 2):
                assert parse_take(subject, d3_file_stem(subject, a, k))["subaction"] == k
                assert parse_take(subject, videopose3d_key(subject, a, k))["subaction"] == k
    # VideoPose3D's 30 keys for S1 (its DATASETS notes), renames applied
    s1 = {"Directions 1", "Directions", "Discussion 1", "Discussion", "Eating 2", "Eating", "Greeting 1", "Greeting",
          "Phoning 1", "Phoning", "Posing 1", "Posing", "Purchases 1", "Purchases", "Sitting 1", "Sitting 2",
          "SittingDown 2", "SittingDown", "Smoking 1", "Smoking", "Photo 1", "Photo", "Waiting 1", "Waiting",
          "Walking 1", "Walking", "WalkDog 1", "WalkDog", "WalkTogether 1", "WalkTogether"}
    assert {videopose3d_key("S1", a, k) for a in ACTIONS for k in (1, 2)} == s1
    assert d3_file_stem("S1", "takingphoto", 1) == "TakingPhoto 1" and d3_file_stem("S6", "takingphoto", 1) == "Photo"
    assert d3_file_stem("S1", "walkingdog", 2) == "WalkingDog" and videopose3d_key("S1", "walkingdog", 2) == "WalkDog"


# --- D3_Positions CDF -------------------------------------------------------------------------

def test_cdf_round_trip(tmp_path):
    import cdflib

    pos = _positions_mm(23)
    path = tmp_path / "S1" / D3 / "Eating 2.cdf"
    write_d3_positions_cdf(path, pos)
    with cdflib.CDF(path) as cdf:
        raw = cdf.varget("Pose")
        assert cdf.varinq("Pose").Data_Type_Description == "CDF_DOUBLE"
    assert raw.shape == (1, 23, 96) and raw.dtype == np.float64
    np.testing.assert_array_equal(raw[0].reshape(23, 32, 3), pos)

    rec = read_d3_positions(path)
    assert rec.clip_id == "S1_eating_1" and rec.source == "h36m_d3"
    assert rec.fps == 50.0 and rec.skeleton == "h36m32" and rec.frame == "z_up"
    assert rec.joints.shape == (1, 23, 32, 3) and rec.joints.dtype == np.float32 and rec.valid.all()
    np.testing.assert_allclose(rec.joints[0], pos / 1000.0, rtol=0, atol=1e-6)
    assert rec.labels == [{"space": "h36m_action", "id": ACTIONS.index("eating"), "name": "eating"}]
    assert rec.source_meta == {"subject": "S1", "action": "eating", "subaction": 1, "file_action": "Eating 2",
                               "split": "train"}
    assert rec.provenance["path"] == f"S1/{D3}/Eating 2.cdf"
    assert rec.provenance["digest"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert rec.provenance["frame_range"] == [0, 23]
    # z up: the head is above the feet in world z
    assert (rec.joints[0, :, 15, 2] > rec.joints[0, :, 3, 2] + 1.0).all()

    again = tmp_path / "again" / "S1" / D3 / "Eating 2.cdf"
    write_d3_positions_cdf(again, pos)
    assert again.read_bytes() == path.read_bytes()
    other = read_d3_positions(path, root=tmp_path.parent)
    assert other.provenance["path"] == f"{tmp_path.name}/S1/{D3}/Eating 2.cdf"


def test_cdf_mat_copy(tmp_path):
    import scipy.io

    pos = _positions_mm(9, seed=1)
    cell = np.empty((1, 1), dtype=object)
    cell[0, 0] = pos.reshape(9, 96)
    path = tmp_path / "S5" / D3 / "SittingDown.cdf.mat"
    path.parent.mkdir(parents=True)
    scipy.io.savemat(path, {"data": cell})
    rec = read_d3_positions(path)
    assert rec.clip_id == "S5_sittingdown_1" and rec.source_meta["split"] == "test"
    np.testing.assert_allclose(rec.joints[0], pos / 1000.0, rtol=0, atol=1e-6)
    assert any("MATLAB" in n for n in rec.provenance["notes"])
    scipy.io.savemat(path, {"pose": cell})
    with pytest.raises(H36MPositionsError, match="SittingDown.cdf.mat: MATLAB variable 'data' missing"):
        read_d3_positions(path)


def _write_cdf_var(path: Path, name: str, data: np.ndarray) -> None:
    from cdflib.cdfwrite import CDF

    path.parent.mkdir(parents=True, exist_ok=True)
    cdf = CDF(path, cdf_spec={"Majority": "row_major"}, delete=True)
    cdf.write_var({"Variable": name, "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1, "Rec_Vary": True,
                   "Dim_Sizes": list(data.shape[1:])}, var_data=data)
    cdf.close()


def test_cdf_errors(tmp_path):
    rel = f"S9/{D3}/Walking 1.cdf"
    path = tmp_path / rel
    pos = _positions_mm(5).reshape(1, 5, 96)

    def fails(reason: str) -> None:
        with pytest.raises(H36MPositionsError) as info:
            read_d3_positions(path, root=tmp_path)
        assert str(info.value).startswith(rel + ": ") and reason in str(info.value), str(info.value)

    _write_cdf_var(path, "Angles", pos)
    fails("CDF variable 'Pose' missing (has: Angles)")
    _write_cdf_var(path, "Pose", pos[:, :, :95])
    fails("expected shape (1, N, 96)")
    _write_cdf_var(path, "Pose", pos / 1000.0)  # metres where mm belong
    fails("wrong unit")
    _write_cdf_var(path, "Pose", pos)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    fails("unreadable CDF")
    path.write_bytes(b"MATLAB 5.0 MAT-file, not a CDF")
    fails("not a CDF file")
    path.write_bytes(b"")
    fails("not a CDF file")
    path.unlink()
    fails("cannot open")


def test_cdf_non_finite_frames_marked_invalid(tmp_path):
    pos = _positions_mm(6)
    pos[2, 5, 1] = np.nan
    path = tmp_path / "S6" / D3 / "Posing 2.cdf"
    write_d3_positions_cdf(path, pos)
    rec = read_d3_positions(path)
    assert rec.clip_id == "S6_posing_1"
    assert rec.valid.tolist() == [[True, True, False, True, True, True]]
    assert any("1 frame(s)" in n for n in rec.provenance["notes"])


# --- VideoPose3D npz --------------------------------------------------------------------------

def test_videopose3d_round_trip_with_renames(tmp_path):
    a, b, c = _positions_mm(7, 1) / 1000.0, _positions_mm(5, 2) / 1000.0, _positions_mm(4, 3) / 1000.0
    path = tmp_path / "data_3d_h36m.npz"
    write_videopose3d_npz(path, {"S7": {"WalkDog": c}, "S1": {"Photo 1": a, "Eating 2": b}})
    clips = VideoPose3DPositions(path)
    assert len(clips) == 3 and clips.clip_ids == ["S1_eating_1", "S1_takingphoto_1", "S7_walkingdog_2"]
    photo = clips.read("S1_takingphoto_1")
    assert photo.source == "h36m_videopose3d" and photo.frame == "z_up" and photo.fps == 50.0
    assert photo.labels == [{"space": "h36m_action", "id": ACTIONS.index("takingphoto"), "name": "takingphoto"}]
    assert photo.source_meta == {"subject": "S1", "action": "takingphoto", "subaction": 1,
                                 "file_action": "TakingPhoto 1", "videopose3d_key": "Photo 1", "split": "train"}
    np.testing.assert_array_equal(photo.joints[0], a.astype(np.float32))
    dog = clips.read(2)
    assert dog.clip_id == "S7_walkingdog_2" and dog.labels[0]["name"] == "walkingdog"
    assert dog.source_meta["file_action"] == "WalkDog"
    assert [r.clip_id for r in clips] == clips.clip_ids
    assert photo.provenance["path"] == "data_3d_h36m.npz"
    assert photo.provenance["digest"] == hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(IndexError):
        clips.read(3)
    with pytest.raises(KeyError):
        clips.read("S1_walking_1")
    # VideoPose3D's own call gives the same structure (and bytes) as the writer
    ref = tmp_path / "ref.npz"
    with open(ref, "wb") as fh:
        np.savez_compressed(fh, positions_3d={"S1": {"Eating 2": b.astype(np.float32), "Photo 1": a.astype(np.float32)},
                                              "S7": {"WalkDog": c.astype(np.float32)}})
    assert ref.read_bytes() == path.read_bytes()


class _Evil:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_videopose3d_refuses_malicious_pickle(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "data_3d_h36m.npz"
    np.savez(path, positions_3d=np.array({"S1": {"Walking 1": _Evil(str(marker))}}, dtype=object))
    with pytest.raises(UnsafePickleError) as info:
        VideoPose3DPositions(path)
    assert "data_3d_h36m.npz" in str(info.value) and "system" in str(info.value)
    assert isinstance(info.value, ReaderError) and not marker.exists()


def test_videopose3d_errors(tmp_path):
    path = tmp_path / "data_3d_h36m.npz"
    good = _positions_mm(4) / 1000.0

    def fails(reason: str) -> None:
        with pytest.raises(H36MPositionsError) as info:
            VideoPose3DPositions(path).read(0)
        assert str(info.value).startswith("data_3d_h36m.npz: ") and reason in str(info.value), str(info.value)

    np.savez_compressed(path, positions_3d=np.zeros((3, 32, 3), np.float32))
    fails("expected a pickled dict (a 0-d object array)")
    np.savez_compressed(path, positions_2d={"S1": {}})
    fails("member positions_3d.npy missing (has: positions_2d.npy)")
    np.savez_compressed(path, positions_3d=[1, 2])
    fails("expected a pickled dict")
    np.savez_compressed(path, positions_3d={"S1": {"Jogging 1": good}})
    fails("positions_3d.npy['S1']['Jogging 1']: 'Jogging 1' is not")
    np.savez_compressed(path, positions_3d={"S1": {"Photo 1": good, "TakingPhoto 1": good}})
    fails("same take as ['Photo 1'] (both S1_takingphoto_1)")
    np.savez_compressed(path, positions_3d={"S1": {"Walking 1": good[:, :17]}})
    fails("['S1']['Walking 1']: expected an (N, 32, 3) float array")
    np.savez_compressed(path, positions_3d={"S1": {"Walking 1": good * 1000.0}})
    fails("wrong unit")
    np.savez_compressed(path, positions_3d={"subject1": {}})
    fails("key 'subject1' is not a subject")
    path.write_bytes(b"PK\x03\x04 truncated")
    fails("not a readable .npz archive")


# --- joint mappings ---------------------------------------------------------------------------

def test_h36m17_and_ltd22_mapping_on_read_record(tmp_path):
    path = tmp_path / "S1" / D3 / "Walking 1.cdf"
    write_d3_positions_cdf(path, _positions_mm(12))
    rec = read_d3_positions(path)
    j = rec.joints
    # sources.md §6.5: 17 joints kept, VideoPose3D order and Martinez names
    keep17 = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
    m17 = map_clip(rec, "h36m17").validate()
    assert m17.skeleton == "h36m17" and m17.joints.shape == (1, 12, 17, 3)
    np.testing.assert_array_equal(m17.joints, j[:, :, keep17])
    assert get_skeleton("h36m17").names == ("Hip", "RHip", "RKnee", "RFoot", "LHip", "LKnee", "LFoot", "Spine",
                                            "Thorax", "Neck/Nose", "Head", "LShoulder", "LElbow", "LWrist",
                                            "RShoulder", "RElbow", "RWrist")
    assert get_skeleton("h36m17").parents == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
    # sides: the body's right is -x at the start (the synthetic walker faces world -y)
    names17 = get_skeleton("h36m17").names
    for right, left in (("RHip", "LHip"), ("RShoulder", "LShoulder"), ("RWrist", "LWrist")):
        assert m17.joints[0, 0, names17.index(right), 0] < m17.joints[0, 0, names17.index(left), 0]
    # sources.md §5.1: the LTD 22
    keep22 = [2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 15, 17, 18, 19, 21, 22, 25, 26, 27, 29, 30]
    m22 = map_clip(rec, "h36m_ltd22").validate()
    assert m22.skeleton == "h36m_ltd22" and m22.joints.shape == (1, 12, 22, 3)
    np.testing.assert_array_equal(m22.joints, j[:, :, keep22])
    assert get_skeleton("h36m_ltd22").names[:4] == ("RightLeg", "RightFoot", "RightToeBase", "RightToeBase_Site")
    # LTD's evaluation copies joints [13, 19, 22, 13, 27, 30] into the dropped [16, 20, 23, 24, 28, 31]:
    # those are the coincident joints of the tree
    np.testing.assert_allclose(j[:, :, [16, 20, 23, 24, 28, 31]], j[:, :, [13, 19, 22, 13, 27, 30]], atol=1e-6)
    assert all("h36m32 -> " in n for n in (m17.provenance["notes"][-1], m22.provenance["notes"][-1]))


# --- synthetic Human3.6M ----------------------------------------------------------------------

def test_synth_d3_agrees_with_correct_fk_of_expmap(synth):
    base = synth["root"] / "h36m"
    assert len(synth["clips"]) == 8 and synth["videopose3d_dropped"] == ["S11_directions_2"]
    to_canonical = np.array(FRAMES["z_up"])[:3, :3]
    vp3d = VideoPose3DPositions(base / "data_3d_h36m.npz")
    assert vp3d.clip_ids == sorted(set(synth["clips"]) - {"S11_directions_2"})
    d3_files = sorted(base.glob(f"S*/{D3}/*.cdf"))
    assert len(d3_files) == 8
    for path in d3_files:
        d3 = read_d3_positions(path)
        meta = d3.source_meta
        expmap = read_h36m_expmap(base / "dataset" / meta["subject"] / f"{meta['action']}_{meta['subaction']}.txt")
        assert d3.clip_id == expmap.clip_id and d3.labels == expmap.labels and d3.frames == expmap.frames
        canonical = d3.joints[0].astype(np.float64) @ to_canonical.T - [0.0, ROOT_HEIGHT_MM / 1000.0, 0.0]
        np.testing.assert_allclose(canonical, expmap.joints[0], rtol=0, atol=5e-6)
        if d3.clip_id in vp3d.clip_ids:
            np.testing.assert_array_equal(vp3d.read(d3.clip_id).joints, d3.joints)
    names = {p.name for p in d3_files}
    assert {"Walking 1.cdf", "TakingPhoto.cdf", "Directions.cdf", "Eating 2.cdf", "SittingDown.cdf",
            "WalkingDog 1.cdf"} <= names


def test_synth_expmap_files_look_real(synth):
    base = Path(synth["expmap_root"])
    sample = SAMPLES / "S1" / "walking_1.txt"
    real_constant = None
    if sample.exists():
        real = parse_expmap_text(sample.read_bytes())
        real_constant = np.flatnonzero(real.std(0) < 1e-4).tolist()
    # sources.md §5.1
    listed = [10, 11, 16, 17, 18, 19, 20, 25, 26, 31, 32, 33, 34, 35, 48, 49, 50, 58, 59, *range(63, 75), 82, 83,
              *range(87, 99)]
    assert list(CONSTANT_COLUMNS) == listed
    for path in sorted(base.glob("S*/*.txt")):
        data = path.read_bytes()
        rows = parse_expmap_text(data, path.name)
        assert np.flatnonzero(rows.std(0) < 1e-4).tolist() == listed
        assert (real_constant is None) or real_constant == listed
        assert np.all(rows[0, :6] == 0) and np.all(rows[:, listed] == 0)
        assert b"-0.0000000" in data and b"\r" not in data and data.endswith(b"\n")
        assert 100 <= rows.shape[0] <= 200
    walk = parse_expmap_text((base / "S1" / "walking_1.txt").read_bytes())
    assert 11.0 < walk[1:, 2].mean() < 14.0  # mm per frame forward, as the real walking files


def test_synth_deterministic(synth, tmp_path):
    def digests(root: Path) -> dict[str, str]:
        return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(root.rglob("*")) if p.is_file()}

    again = synth_h36m(tmp_path / "a", n_clips=8, seed=5)
    assert again["clips"] == synth["clips"]
    assert digests(tmp_path / "a") == digests(synth["root"])
    other = synth_h36m(tmp_path / "b", n_clips=8, seed=6)
    assert digests(tmp_path / "b") != digests(synth["root"]) and other["files"] == 17
    with pytest.raises(ValueError):
        synth_h36m(tmp_path / "c", n_clips=211, seed=0)


def test_convert_cli_d3_and_videopose3d(synth, tmp_path):
    base = synth["root"] / "h36m"
    for args, clip_id in ((["--source", "h36m-d3", str(base / "S1" / D3 / "Walking 1.cdf")], "S1_walking_1"),
                          (["--source", "videopose3d", str(base / "data_3d_h36m.npz"), "--index", "0"],
                           sorted(set(synth["clips"]) - set(synth["videopose3d_dropped"]))[0])):
        out = tmp_path / "out.npz"
        done = subprocess.run([sys.executable, "-m", "pipeline", "convert", *args, "-o", str(out)],
                              capture_output=True, text=True, cwd=REPO)
        assert done.returncode == 0, done.stderr
        with np.load(out, allow_pickle=False) as z:
            meta = json.loads(str(z["metadata"]))
            assert meta["clip_id"] == clip_id and meta["frame"]["tag"] == "z_up" and z["joints"].shape[2] == 32
