"""HumanML3D as a source: index.csv rows and their mapping to our clip ids, the 20-fps step rule,
lead-in trims, crops, mirroring, texts, splits, fuzzing, and the synthetic release writer.

The real index.csv (../shared/samples/humanact12/humanml3d_index.csv) and the shipped
new_joints sample are used when ../shared exists; those tests skip otherwise.
"""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.skeletons import SMPLH_52, T2M_22
from stages.readers import humanml3d as hm
from stages.readers.humanact12 import read_raw_file
from stages.readers.humanml3d import HumanML3DFormatError, IndexRow, TextLine
from stages.synth import humanact12_writer as haw
from stages.synth.humanml3d_writer import synth_humanml3d

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
REAL_INDEX = SHARED / "samples" / "humanact12" / "humanml3d_index.csv"
REAL_JOINTS = SHARED / "samples" / "humanml3d" / "new_joints_012314.npy"
HEADER = b"source_path,start_frame,end_frame,new_name\n"
README_LINE = ("a man kicks something or someone with his left leg.#a/DET man/NOUN kick/VERB something/PRON "
               "or/CCONJ someone/PRON with/ADP his/DET left/ADJ leg/NOUN#0.0#0.0")


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared)")


def _index(*lines: str) -> bytes:
    return HEADER + "".join(line + "\n" for line in lines).encode()


def _row(path: str, start: int = 0, end: int = 10, name: str = "000000") -> IndexRow:
    (row,) = hm.parse_index_csv(_index(f"{path},{start},{end},{name}.npy"), "index.csv")
    return row


# -- the real index.csv -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real_rows() -> list[IndexRow]:
    _need(REAL_INDEX)
    return hm.parse_index_csv(REAL_INDEX.read_bytes(), "index.csv")


def test_real_index_parses_every_row(real_rows):
    assert len(real_rows) == 14616
    assert [r.error for r in real_rows if r.error] == []
    counts = collections.Counter(r.source for r in real_rows)
    assert counts == {"humanact12": 1191, "amass": 13425}
    assert [r.new_name for r in real_rows] == [f"{i:06d}" for i in range(14616)]
    assert [r.line for r in real_rows] == list(range(2, 14618))
    first, second = real_rows[0], real_rows[1]
    assert (first.dataset, first.source, first.source_clip_id, first.start_frame, first.end_frame) == (
        "KIT", "amass", "KIT/3/kick_high_left02_poses", 0, 117)
    assert (second.source, second.source_clip_id, second.start_frame, second.end_frame) == (
        "humanact12", "P11G01R02F1812T1847A0402", 0, -1)
    assert collections.Counter(r.dataset for r in real_rows)["Eyes_Japan_Dataset"] == 1465


def test_real_index_edge_cases(real_rows):
    by_name = {r.new_name: r for r in real_rows}
    # The two 1-frame crops, hence the 29,228 ids of all.txt (humanml3d_t2mgpt.md §3.4 #7).
    assert [(by_name[n].start_frame, by_name[n].end_frame) for n in ("009707", "011059")] == [(0, 1), (0, 1)]
    assert all(r.end_frame == -1 and r.start_frame == 0 for r in real_rows if r.source == "humanact12")
    assert all(0 <= r.start_frame < r.end_frame for r in real_rows if r.source == "amass")
    spaced = by_name["000034"]  # a path with two spaces in a row survives as written
    assert spaced.source_clip_id == "ACCAD/Female1Running_c3d/C19 -  run to hop to walk_poses"


def test_component_classification_matches_the_notebooks_substring_tests(real_rows):
    """The notebook tests substrings of the path; we test the dataset folder. Same on the real rows."""
    for row in real_rows:
        assert ("humanact12" in row.source_path) == (row.source == "humanact12")
        for dataset in hm.LEAD_IN_TRIM_SECONDS:
            assert (dataset in row.source_path) == (row.dataset == dataset)


def test_humanact12_clip_ids_are_those_of_the_raw_reader(real_rows, tmp_path):
    rows = [r for r in real_rows if r.source == "humanact12"][:5]
    for row in rows:
        name = row.source_clip_id + ".npy"
        np.save(tmp_path / name, np.zeros((3, 24, 3)))
        assert read_raw_file(tmp_path / name).clip_id == row.source_clip_id


# -- step rule, trims, pose_data ------------------------------------------------------------------------
@pytest.mark.parametrize("fps, step", [(120.0, 6), (100.0, 5), (60.0, 3), (250.0, 12), (59.9999885559082, 2),
                                       (50.0, 2), (120.00004577636719, 6), (150.0, 7), (20.0, 1), (30.0, 1),
                                       (np.float64(120.0), 6)])
def test_downsample_step_table(fps, step):
    assert hm.downsample_step(fps) == step
    assert hm.pose_data_fps(fps) == pytest.approx(fps / step)


@pytest.mark.parametrize("fps", [19.999, 0.0, -120.0, float("nan"), float("inf"), "fast", None])
def test_downsample_step_refuses(fps):
    with pytest.raises(HumanML3DFormatError, match="frame rate"):
        hm.downsample_step(fps, where="x.npz")


def test_lead_in_trim_table():
    assert hm.TARGET_FPS == 20
    assert hm.LEAD_IN_TRIM_SECONDS == {"Eyes_Japan_Dataset": 3, "MPI_HDM05": 3, "TotalCapture": 1,
                                       "MPI_Limits": 1, "Transitions_mocap": 0.5}
    assert {d: hm.lead_in_frames(d) for d in hm.LEAD_IN_TRIM_SECONDS} == {
        "Eyes_Japan_Dataset": 60, "MPI_HDM05": 60, "TotalCapture": 20, "MPI_Limits": 20, "Transitions_mocap": 10}
    assert hm.lead_in_frames("CMU") == hm.lead_in_frames("KIT") == 0


def test_amass_pose_data_steps_then_swaps_axes():
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(25, 52, 3))
    out = hm.amass_pose_data(joints, 120.0)
    assert out.shape == (5, 52, 3)  # frames 0, 6, 12, 18, 24
    np.testing.assert_array_equal(out, joints[[0, 6, 12, 18, 24]][..., [0, 2, 1]])
    swap = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(out, np.dot(joints[::6], swap))
    assert hm.amass_pose_data(joints, 250.0).shape[0] == 3  # frames 0, 12, 24
    with pytest.raises(ValueError, match="T, J, 3"):
        hm.amass_pose_data(joints[..., :2], 120.0)


# -- crops --------------------------------------------------------------------------------------------
def _coded_pose(frames: int, joints: int = 22) -> np.ndarray:
    """pose[t, j] = (t + 1, 100 + j, 1000 + t): every value says where it came from."""
    t, j = np.meshgrid(np.arange(frames), np.arange(joints), indexing="ij")
    return np.stack([t + 1.0, 100.0 + j, 1000.0 + t], axis=-1)


def _reference_crop(pose: np.ndarray, source_path: str, start: int, end: int) -> np.ndarray:
    """The segment cell of raw_pose_processing.ipynb, paraphrased: substring tests on the path."""
    data = pose.copy()
    if "humanact12" not in source_path:
        for name, seconds in (("Eyes_Japan_Dataset", 3), ("MPI_HDM05", 3), ("TotalCapture", 1), ("MPI_Limits", 1),
                              ("Transitions_mocap", 0.5)):
            if name in source_path:
                data = data[int(seconds * 20):]
        data = data[start:end]
        data[..., 0] *= -1
    return data


@pytest.mark.parametrize("path, start, end, frames", [
    ("./pose_data/Eyes_Japan_Dataset/aita/walk-01-aita_poses.npy", 5, 10, 100),
    ("./pose_data/MPI_HDM05/bk/HDM_bk_01_poses.npy", 0, 1000, 80),  # end past the clip: cut short
    ("./pose_data/TotalCapture/s1/acting1_poses.npy", 3, 7, 30),
    ("./pose_data/MPI_Limits/03099/op2_poses.npy", 0, 5, 40),
    ("./pose_data/Transitions_mocap/mazen_c3d/jump_poses.npy", 2, 12, 50),
    ("./pose_data/CMU/01/01_01_poses.npy", 10, -1, 40),  # Python slice: -1 drops the last frame
    ("./pose_data/KIT/3/kick_poses.npy", -5, 40, 40),  # negative start counts from the end
    ("./pose_data/humanact12/humanact12/P01G01R01F0000T0010A0101.npy", 0, -1, 11),
])
def test_crop_matches_the_notebook(path, start, end, frames):
    row = _row(path, start, end)
    pose = _coded_pose(frames)
    out = hm.crop_index_row(pose, row)
    np.testing.assert_array_equal(out, _reference_crop(pose, path, start, end))
    first, stop = hm.crop_frame_range(row, frames)
    assert stop - first == out.shape[0]
    if row.source == "amass":
        np.testing.assert_array_equal(out[:, 0, 0], -(np.arange(first, stop) + 1.0))


def test_crop_trims_slices_and_negates_x():
    pose = _coded_pose(100)
    out = hm.crop_index_row(pose, _row("./pose_data/Eyes_Japan_Dataset/a/b_poses.npy", 5, 10))
    assert out.shape == (5, 22, 3)
    np.testing.assert_array_equal(out[:, 0, 0], -np.arange(66.0, 71.0))  # frames 65..69, x negated
    np.testing.assert_array_equal(out[:, :, 1], np.broadcast_to(100.0 + np.arange(22), (5, 22)))
    np.testing.assert_array_equal(out[:, 0, 2], 1000.0 + np.arange(65, 70))
    assert pose[65, 0, 0] == 66.0  # the input is untouched


def test_crop_leaves_humanact12_unchanged():
    pose = _coded_pose(12, joints=24)
    row = _row("./pose_data/humanact12/humanact12/P01G01R01F0000T0011A0101.npy", 0, -1)
    out = hm.crop_index_row(pose, row)
    np.testing.assert_array_equal(out, pose)
    assert out is not pose
    assert hm.crop_frame_range(row, 12) == (0, 12)


@pytest.mark.parametrize("path, start, end, frames", [
    ("./pose_data/Eyes_Japan_Dataset/a/b_poses.npy", 0, 10, 60),  # all frames are lead-in
    ("./pose_data/CMU/01/01_01_poses.npy", 50, 60, 40),  # starts past the end
    ("./pose_data/CMU/01/01_01_poses.npy", -3, 2, 40),  # end before start once resolved
])
def test_empty_crop_raises(path, start, end, frames):
    row = _row(path, start, end)
    with pytest.raises(HumanML3DFormatError, match=r"line 2 \(000000.*is empty"):
        hm.crop_index_row(_coded_pose(frames), row)
    first, stop = hm.crop_frame_range(row, frames)
    assert first == stop


def test_crop_refuses_error_rows():
    row = _row("../../etc/passwd.npy")
    assert row.error
    with pytest.raises(HumanML3DFormatError, match="unusable row"):
        hm.crop_index_row(_coded_pose(20), row)
    with pytest.raises(HumanML3DFormatError, match="unusable row"):
        hm.crop_frame_range(row, 20)


# -- mirror -------------------------------------------------------------------------------------------
def test_mirror_lists_are_humanml3ds():
    assert hm.BODY_RIGHT == (2, 5, 8, 11, 14, 17, 19, 21)
    assert hm.BODY_LEFT == (1, 4, 7, 10, 13, 16, 18, 20)
    assert hm.HAND_LEFT == (22, 23, 24, 34, 35, 36, 25, 26, 27, 31, 32, 33, 28, 29, 30)
    assert hm.HAND_RIGHT == (43, 44, 45, 46, 47, 48, 40, 41, 42, 37, 38, 39, 49, 50, 51)
    assert hm.mirror_permutation(22) == T2M_22.mirror
    perm52 = hm.mirror_permutation(52)
    assert perm52[:22] == SMPLH_52.mirror[:22]
    # By chain position, not by name: left index1 <-> right pinky1, left thumb1 <-> right ring1.
    names = SMPLH_52.names
    assert (names[22], names[perm52[22]]) == ("left_index1", "right_pinky1")
    assert (names[34], names[perm52[34]]) == ("left_thumb1", "right_ring1")
    assert (names[25], names[perm52[25]]) == ("left_middle1", "right_middle1")
    assert perm52 != SMPLH_52.mirror


@pytest.mark.parametrize("joints", [22, 52])
def test_mirror_swaps_and_negates_and_is_an_involution(joints):
    rng = np.random.default_rng(joints)
    pose = rng.normal(size=(7, joints, 3))
    out = hm.mirror_joints(pose)
    right = hm.BODY_RIGHT + (hm.HAND_RIGHT if joints == 52 else ())
    left = hm.BODY_LEFT + (hm.HAND_LEFT if joints == 52 else ())
    flip = np.array([-1.0, 1.0, 1.0])
    for r, left_joint in zip(right, left):
        np.testing.assert_array_equal(out[:, r], pose[:, left_joint] * flip)
        np.testing.assert_array_equal(out[:, left_joint], pose[:, r] * flip)
    for centre in sorted(set(range(joints)) - set(right) - set(left)):
        np.testing.assert_array_equal(out[:, centre], pose[:, centre] * flip)
    np.testing.assert_array_equal(hm.mirror_joints(out), pose)
    np.testing.assert_array_equal(hm.mirror_joints(pose[None])[0], out)  # (P, T, J, 3) too
    assert pose[0, 1, 0] == out[0, 2, 0] * -1  # input untouched


@pytest.mark.parametrize("joints", [21, 23, 30, 55])
def test_mirror_refuses_other_joint_counts(joints):
    with pytest.raises(ValueError, match="22 .*24 .* or 52"):
        hm.mirror_joints(np.zeros((2, joints, 3)))


def test_mirror_24_joints_reference_leaves_the_smpl_hands_and_fixed_swaps_them():
    pose = np.random.default_rng(24).normal(size=(5, 24, 3))
    flip = np.array([-1.0, 1.0, 1.0])
    ref, fixed = hm.mirror_joints(pose), hm.mirror_joints(pose, mode="fixed")
    np.testing.assert_array_equal(ref[:, :22], hm.mirror_joints(pose[:, :22]))
    np.testing.assert_array_equal(ref[:, 22:], pose[:, 22:] * flip)  # the reference's quirk
    np.testing.assert_array_equal(fixed[:, 22], pose[:, 23] * flip)
    np.testing.assert_array_equal(fixed[:, 23], pose[:, 22] * flip)
    np.testing.assert_array_equal(hm.mirror_joints(fixed, mode="fixed"), pose)
    with pytest.raises(ValueError, match="mode"):
        hm.mirror_joints(pose, mode="other")


def _chirality(joints: np.ndarray) -> np.ndarray:
    """Per frame: (left hip - right hip) x (neck - pelvis) . (toes - ankles); > 0 for a body whose
    left is at +x when it faces +z with y up (the HumanML3D convention)."""
    across, up = joints[:, 1] - joints[:, 2], joints[:, 12] - joints[:, 0]
    forward = joints[:, 10] - joints[:, 7] + joints[:, 11] - joints[:, 8]
    return np.einsum("ti,ti->t", np.cross(across, up), forward)


def test_mirror_keeps_a_valid_body_on_the_real_sample():
    """Negating x alone flips the body's handedness; swapping left/right restores it."""
    _need(REAL_JOINTS)
    joints = np.load(REAL_JOINTS, allow_pickle=False)
    assert joints.shape == (170, 22, 3)
    assert (_chirality(joints) > 0).mean() > 0.95
    mirrored = hm.mirror_joints(joints)
    assert (_chirality(mirrored) > 0).mean() > 0.95
    negated_only = joints * np.array([-1.0, 1.0, 1.0], dtype=np.float32)
    assert (_chirality(negated_only) > 0).mean() < 0.05
    np.testing.assert_array_equal(hm.mirror_joints(mirrored), joints)


# -- escaping and malformed index rows ------------------------------------------------------------------
@pytest.mark.parametrize("path, reason", [
    ("../../etc/passwd.npy", "climbs"), ("./pose_data/../../secret.npy", "climbs"),
    ("/abs/pose_data/KIT/a.npy", "absolute"), ("C:/pose_data/KIT/a.npy", "absolute"),
    ("pose_data\\KIT\\a.npy", "absolute"), ("./other/KIT/a.npy", "pose_data"),
    ("./pose_data/a.npy", "pose_data"), ("./pose_data/KIT/3/a.npz", ".npy"), ("./pose_data/KIT/.npy", ".npy"),
    ("./pose_data/humanact12/humanact12/P99G01R01F0000T0010A0101.npy", "performer"),
    ("./pose_data/KIT/3/a\tb.npy", "control"), (".", "root"), ("", "empty"),
])
def test_unusable_paths_become_error_rows(path, reason):
    rows = hm.parse_index_csv(_index("./pose_data/KIT/3/ok_poses.npy,0,10,000000.npy",
                                     f"\"{path}\",0,10,000001.npy",
                                     "./pose_data/CMU/01/01_01_poses.npy,0,5,000002.npy"), "index.csv")
    assert [r.error is None for r in rows] == [True, False, True]
    assert "index.csv: line 3" in rows[1].error and reason in rows[1].error
    assert rows[1].source_path == path and rows[1].new_name == "000001"


def test_empty_crop_rows_are_error_rows():
    rows = hm.parse_index_csv(_index("./pose_data/KIT/3/a.npy,10,10,000000.npy",
                                     "./pose_data/KIT/3/a.npy,10,-1,000001.npy"), "index.csv")
    assert "empty" in rows[0].error and rows[1].error is None


@pytest.mark.parametrize("data, line, reason", [
    (b"", 1, "empty file"),
    (b"source_path,start_frame,end_frame\n", 1, "header"),
    (b"path,start,end,name\n", 1, "header"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10\n", 2, "4 fields"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10,000000.npy,\n", 2, "4 fields"),
    (HEADER + b"./pose_data/KIT/a.npy,0,1.5,000000.npy\n", 2, "end_frame '1.5' is not an integer"),
    (HEADER + b"./pose_data/KIT/a.npy,,10,000000.npy\n", 2, "start_frame '' is not an integer"),
    (HEADER + b"./pose_data/KIT/a.npy, 0,10,000000.npy\n", 2, "not an integer"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10,000000.npy\n./pose_data/KIT/b.npy,0,10,000000.npy\n", 3,
     "already used on line 2"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10,000000\n", 2, "new_name"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10,../000000.npy\n", 2, "new_name"),
    (HEADER + b"./pose_data/KIT/a.npy,0,10,M000000.npy\n", 2, "new_name"),
    (HEADER + b"\n\n./pose_data/KIT/\xff.npy,0,10,000000.npy\n", 4, "not UTF-8"),
    (HEADER + b"\"./pose_data/KIT/a.npy,0,10,000000.npy\n", 2, "malformed CSV"),
    (HEADER + b"./pose_data/KIT/a.npy,0,99999999999999999999,000000.npy\n", 2, "out of range"),
])
def test_malformed_index_raises_with_line(data, line, reason):
    with pytest.raises(HumanML3DFormatError) as err:
        hm.parse_index_csv(data, "humanml3d/index.csv")
    assert f"humanml3d/index.csv: line {line}:" in str(err.value)
    assert reason in str(err.value)


def test_index_accepts_bom_crlf_quotes_and_blank_lines():
    text = ("\ufeffsource_path,start_frame,end_frame,new_name\r\n"
            "\"./pose_data/ACCAD/x/A, b_poses.npy\",0,10,000000.npy\r\n\r\n"
            "./pose_data//CMU/./01/01_01_poses.npy,3,-1,000001.npy\r\n\r\n")
    rows = hm.parse_index_csv(text.encode("utf-8"), "index.csv")
    assert [(r.line, r.source_clip_id, r.start_frame, r.end_frame) for r in rows] == [
        (2, "ACCAD/x/A, b_poses", 0, 10), (4, "CMU/01/01_01_poses", 3, -1)]
    assert hm.parse_index_csv(HEADER, "index.csv") == []


# -- texts --------------------------------------------------------------------------------------------
def test_readme_text_line():
    (line,) = hm.parse_text_file((README_LINE + "\n").encode(), "texts/000000.txt")
    assert line.caption == "a man kicks something or someone with his left leg."
    assert line.tokens == ["a/DET", "man/NOUN", "kick/VERB", "something/PRON", "or/CCONJ", "someone/PRON",
                           "with/ADP", "his/DET", "left/ADJ", "leg/NOUN"]
    assert (line.start, line.end) == (0.0, 0.0)
    assert hm.format_text_line(line) == README_LINE
    assert hm.to_captions([line]) == [{"text": line.caption, "start": 0.0, "end": 0.0}]


def test_text_file_times_nan_crlf_hash_and_blank_lines():
    data = ("a person walks.#a/DET person/NOUN walk/VERB#nan#nan\r\n"
            "\r\n"
            "then jumps.#then/ADV jump/VERB#2.5#4.0\r\n"
            "step #1 of the dance#step/NOUN of/ADP the/DET dance/NOUN#0#1e1\n"
            "  no tokens at all  ##0.0#0.0").encode()
    lines = hm.parse_text_file(data, "t.txt")
    assert [(x.caption, x.start, x.end) for x in lines] == [
        ("a person walks.", 0.0, 0.0), ("then jumps.", 2.5, 4.0), ("step #1 of the dance", 0.0, 10.0),
        ("no tokens at all  ", 0.0, 0.0)]  # the line is stripped, not the caption
    assert lines[3].tokens == []
    assert hm.to_captions(lines)[1] == {"text": "then jumps.", "start": 2.5, "end": 4.0}


@pytest.mark.parametrize("line, reason", [
    ("a caption#a/DET#0.0", "caption#tokens#start#end"), ("just text", "1 field"), ("#a/DET#0.0#0.0", "empty caption"),
    ("cap#a/DET  man/NOUN#0.0#0.0", "token ''"), ("cap#a/DET man#0.0#0.0", "token 'man'"),
    ("cap#a/b/DET#0.0#0.0", "token 'a/b/DET'"), ("cap#a/DET#zero#0.0", "start 'zero'"),
    ("cap#a/DET#0.0#inf", "finite"), ("cap#a/DET#-1.0#2.0", "finite"), ("cap#a/DET#3.0#1.0", "before start"),
    ("cap#a/DET#3.0#nan", "before start"), ("cap#a/DET#1,5#2.0", "not a number"),
])
def test_malformed_text_lines_raise_with_line(line, reason):
    data = f"{README_LINE}\n\n{line}\n".encode()
    with pytest.raises(HumanML3DFormatError) as err:
        hm.parse_text_file(data, "texts/000123.txt")
    assert "texts/000123.txt: line 3:" in str(err.value) and reason in str(err.value)


def test_text_file_not_utf8():
    with pytest.raises(HumanML3DFormatError, match="line 2: not UTF-8"):
        hm.parse_text_file(README_LINE.encode() + b"\ncaf\xe9#a/DET#0.0#0.0\n", "t.txt")


@pytest.mark.parametrize("text, mirrored", [
    ("a person turns left.", "a person turns right."),
    ("Left arm up, RIGHT leg out", "Right arm up, LEFT leg out"),
    ("spins clockwise then counterclockwise", "spins counterclockwise then clockwise"),
    ("Counter-clockwise, anticlockwise and counter clockwise", "Clockwise, clockwise and clockwise"),
    ("a left-handed throw to the right/NOUN", "a right-handed throw to the left/NOUN"),
    ("leftover rightly bright cleft", "leftover rightly bright cleft"),
    ("moves leftwards, then rightward", "moves rightwards, then leftward"),
    ("a person makes a turn to the right.", "a person makes a turn to the left."),
])
def test_mirror_caption(text, mirrored):
    assert hm.mirror_caption(text) == mirrored


def test_mirror_text_line_swaps_tokens_too():
    (line,) = hm.parse_text_file(b"turn to the right#turn/VERB to/ADP the/DET right/NOUN#1.0#2.0", "t.txt")
    assert hm.mirror_text_line(line) == TextLine("turn to the left", ["turn/VERB", "to/ADP", "the/DET", "left/NOUN"],
                                                 1.0, 2.0)


_WORDS = ["left", "right", "Left", "RIGHT", "clockwise", "counterclockwise", "Clockwise", "leftwards", "a",
          "person", "leftover", "turns", "-", ",", ".", "hand", "right-hand", "bright"]


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(_WORDS), max_size=12), st.sampled_from([" ", "", "  "]))
def test_mirror_caption_is_an_involution(words, sep):
    text = sep.join(words)
    assert hm.mirror_caption(hm.mirror_caption(text)) == text


# -- splits -------------------------------------------------------------------------------------------
def test_parse_split_file():
    assert hm.parse_split_file(b"000000\r\n000001\nM000000\n\n", "train.txt") == ["000000", "000001", "M000000"]
    assert hm.parse_split_file(b"", "val.txt") == []


@pytest.mark.parametrize("data, line, reason", [
    (b"000000\n000001\n000000\n", 3, "already listed on line 1"),
    (b"000000\n000001.npy\n", 2, "not a HumanML3D id"), (b"000000 000001\n", 1, "not a HumanML3D id"),
    (b"../000000\n", 1, "not a HumanML3D id"), (b"MM000000\n", 1, "not a HumanML3D id"),
])
def test_malformed_split_file(data, line, reason):
    with pytest.raises(HumanML3DFormatError) as err:
        hm.parse_split_file(data, "train.txt")
    assert f"train.txt: line {line}:" in str(err.value) and reason in str(err.value)


def _splits() -> dict[str, list[str]]:
    train, val, test = ["000000", "M000000", "000003"], ["000001", "M000001"], ["000002", "M000002"]
    return {"train": train, "val": val, "test": test, "train_val": val + train, "all": test + val + train}


def test_split_table_consistent():
    table = hm.split_table(_splits())
    assert list(table) == sorted(table)
    assert table == {"000000": "train", "000001": "val", "000002": "test", "000003": "train",
                     "M000000": "train", "M000001": "val", "M000002": "test"}
    assert hm.split_table({"train": ["000000"], "test": ["000001"]}) == {"000000": "train", "000001": "test"}


@pytest.mark.parametrize("edit, reason", [
    (lambda s: s["test"].append("000003"), "in both train.txt and test.txt"),
    (lambda s: s["train_val"].remove("000001"), "train_val.txt is not train \\+ val"),
    (lambda s: s["all"].append("000099"), "all.txt is not train \\+ val \\+ test"),
    (lambda s: s.update(extra=["000000"]), "unknown split"),
    (lambda s: s.pop("test"), "all.txt given without test.txt"),
    (lambda s: (s["train"].remove("M000000"), s["val"].append("M000000"), s["train_val"].sort()),
     "000000 is in train.txt but its mirror M000000 in val.txt"),
])
def test_split_table_inconsistent(edit, reason):
    splits = _splits()
    edit(splits)
    with pytest.raises(HumanML3DFormatError, match=reason):
        hm.split_table(splits)


# -- fuzz ---------------------------------------------------------------------------------------------
_TEXT_ALPHABET = st.sampled_from(list("ab #/ .0123456789-+eEnaN\r\n\t\x00\xe9") + ["nan", "NOUN", "\u2028"])


@settings(max_examples=250, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=200),
                 st.lists(_TEXT_ALPHABET, max_size=60).map(lambda c: "".join(c).encode("utf-8"))))
def test_fuzz_text_parser_raises_only_format_errors(data):
    try:
        lines = hm.parse_text_file(data, "t.txt")
    except HumanML3DFormatError as exc:
        assert "t.txt: line " in str(exc)
        return
    for line in lines:
        assert line.caption.strip() and 0.0 <= line.start and (line.end >= line.start)
        assert all(t.count("/") == 1 for t in line.tokens)


_CSV_ALPHABET = st.sampled_from(list(",\"./-0123456789 \r\n\x00\\:") + [
    "pose_data", "pose_data/", "KIT", "humanact12", "..", ".npy", "000001.npy", "\ufeff",
    "P01G01R01F0000T0010A0101"])


def _fuzz_index() -> st.SearchStrategy[bytes]:
    body = st.lists(_CSV_ALPHABET, max_size=60).map(lambda c: "".join(c).encode("utf-8"))
    return st.one_of(st.binary(max_size=200), body, body.map(lambda b: HEADER + b),
                     st.lists(st.tuples(st.sampled_from(["./pose_data/KIT/1/a.npy", "../x.npy", "/x.npy",
                                                         "./pose_data/humanact12/humanact12/"
                                                         "P01G01R01F0000T0010A0101.npy", "a,b", "\"q\""]),
                                        st.integers(-3, 5), st.integers(-3, 5), st.integers(0, 3)),
                              max_size=5).map(lambda rows: HEADER + "".join(
                                  f"{p},{s},{e},{n:06d}.npy\n" for p, s, e, n in rows).encode()))


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_fuzz_index())
def test_fuzz_index_parser_raises_only_format_errors(data):
    try:
        rows = hm.parse_index_csv(data, "index.csv")
    except HumanML3DFormatError as exc:
        assert "index.csv: line " in str(exc)
        return
    for row in rows:
        if row.error is None:
            assert row.source in ("amass", "humanact12")
            assert ".." not in row.source_clip_id.split("/") and not row.source_clip_id.startswith("/")
        pose = _coded_pose(8)
        try:
            hm.crop_index_row(pose, row)
        except HumanML3DFormatError:
            pass


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=120) | st.lists(st.sampled_from(list("M0123 \r\n.x")), max_size=40).map(
    lambda c: "".join(c).encode()))
def test_fuzz_split_parser_raises_only_format_errors(data):
    try:
        ids = hm.parse_split_file(data, "test.txt")
    except HumanML3DFormatError:
        return
    assert len(ids) == len(set(ids))


# -- the synthetic release ----------------------------------------------------------------------------
def _amass_clips() -> list[dict]:
    return [
        {"rel": "CMU/01/01_01_poses.npz", "fps": 120.0, "frames": 600, "dataset": "CMU", "action": "walk"},
        {"rel": "KIT/3/kick high_poses.npz", "fps": 100.0, "frames": 437, "dataset": "KIT", "action": "jump"},
        {"rel": "Eyes_Japan_Dataset/aita/wave-01-aita_poses.npz", "fps": 250.0, "frames": 1900,
         "dataset": "Eyes_Japan_Dataset", "action": "wave"},
        {"rel": "SSM_synced/20160330_03333/punch_kick_sync_poses.npz", "fps": 59.9999885559082, "frames": 240,
         "dataset": "SSM_synced", "action": "throw"},
        {"rel": "Transitions_mocap/mazen_c3d/sit_poses.npz", "fps": 120.0, "frames": 900,
         "dataset": "Transitions_mocap", "action": "sit"},
        {"rel": "MPI_HDM05/bk/HDM_bk_short_poses.npz", "fps": 120.0, "frames": 300, "dataset": "MPI_HDM05",
         "action": "arm_raise"},  # 50 frames at 20 fps, all lead-in: no row
        {"rel": "CMU/01/01_01_stageii.npz", "fps": 60.0, "frames": 300, "dataset": "CMU", "action": "walk",
         "layout": "smplx"},  # HumanML3D uses SMPL+H G only: no row
    ]


def _humanact12_names() -> list[str]:
    return [haw.raw_file_name(1, 1, 1, 0, 40, 201), haw.raw_file_name(2, 1, 3, 100, 180, 1202),
            haw.raw_file_name(12, 3, 4, 5, 65, 701)]


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_writer_round_trip(tmp_path):
    clips = _amass_clips()
    summary = synth_humanml3d(tmp_path, clips, _humanact12_names(), seed=7)
    base = tmp_path / "humanml3d"
    assert summary["skipped"] == ["CMU/01/01_01_stageii.npz", "MPI_HDM05/bk/HDM_bk_short_poses.npz"]
    rows = hm.parse_index_csv((base / "index.csv").read_bytes(), "index.csv")
    assert len(rows) == summary["rows"] == summary["amass_rows"] + summary["humanact12_rows"]
    assert summary["humanact12_rows"] == 3 and all(r.error is None for r in rows)
    assert [r.new_name for r in rows] == [f"{i:06d}" for i in range(len(rows))]
    per_source = collections.Counter(r.source_clip_id for r in rows)
    assert max(per_source.values()) >= 2  # several crops of one source
    assert {r.source_clip_id for r in rows if r.source == "humanact12"} == {n[:-4] for n in _humanact12_names()}
    by_id = {c["rel"][:-4]: c for c in clips}
    for row in rows:
        if row.source == "humanact12":
            assert (row.start_frame, row.end_frame) == (0, -1)
            continue
        clip = by_id[row.source_clip_id]
        zup = np.random.default_rng(0).normal(size=(clip["frames"], 22, 3))
        cropped = hm.crop_index_row(hm.amass_pose_data(zup, clip["fps"]), row)
        assert cropped.shape[0] == row.end_frame - row.start_frame >= 2  # the crop fits the trimmed clip
        trimmed = len(range(0, clip["frames"], hm.downsample_step(clip["fps"]))) - hm.lead_in_frames(row.dataset)
        assert cropped.shape[0] >= min(trimmed, 40)
    ids = [r.new_name for r in rows]
    durations = {r.new_name: (r.end_frame - r.start_frame) / 20 for r in rows if r.source == "amass"}
    sub_ranges = 0
    for clip_id in ids:
        lines = hm.parse_text_file((base / "texts" / f"{clip_id}.txt").read_bytes(), f"{clip_id}.txt")
        mirrored = hm.parse_text_file((base / "texts" / f"M{clip_id}.txt").read_bytes(), f"M{clip_id}.txt")
        assert lines and mirrored == [hm.mirror_text_line(x) for x in lines]
        for line in lines:
            if (line.start, line.end) != (0.0, 0.0):
                sub_ranges += 1
                assert 0.0 <= line.start < line.end <= durations[clip_id]
    assert sub_ranges > 0
    assert any("left" in (base / "texts" / f"{i}.txt").read_text() for i in ids)
    files = {s: hm.parse_split_file((base / f"{s}.txt").read_bytes(), f"{s}.txt")
             for s in ("train", "val", "test", "train_val", "all")}
    table = hm.split_table(files)
    assert set(table) == set(ids) | {f"M{i}" for i in ids}
    assert all(table[i] == table[f"M{i}"] for i in ids)
    assert all(files[s] for s in ("train", "val", "test"))
    assert summary["splits"] == {s: len(v) for s, v in files.items()}


def test_writer_is_deterministic(tmp_path):
    first = synth_humanml3d(tmp_path / "a", _amass_clips(), _humanact12_names(), seed=3)
    second = synth_humanml3d(tmp_path / "b", list(reversed(_amass_clips())), _humanact12_names()[::-1], seed=3)
    other = synth_humanml3d(tmp_path / "c", _amass_clips(), _humanact12_names(), seed=4)
    tree = _tree(tmp_path / "a" / "humanml3d")
    assert tree == _tree(tmp_path / "b" / "humanml3d")
    assert tree != _tree(tmp_path / "c" / "humanml3d")
    assert {k: v for k, v in first.items() if k not in ("folder", "index")} == {
        k: v for k, v in second.items() if k not in ("folder", "index")}
    assert other["rows"] >= 1


def test_writer_refuses_bad_clips(tmp_path):
    with pytest.raises(ValueError, match="climbs"):
        synth_humanml3d(tmp_path, [{"rel": "../x_poses.npz", "fps": 120.0, "frames": 100, "dataset": ".."}],
                        [], seed=0)
    with pytest.raises(ValueError, match="dataset"):
        synth_humanml3d(tmp_path, [{"rel": "CMU/1/a.npz", "fps": 120.0, "frames": 100, "dataset": "KIT"}], [], 0)
    with pytest.raises(HumanML3DFormatError, match="frame rate"):
        synth_humanml3d(tmp_path, [{"rel": "CMU/1/a.npz", "fps": 15.0, "frames": 100, "dataset": "CMU"}], [], 0)
