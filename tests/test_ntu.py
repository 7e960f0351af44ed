"""NTU RGB+D reader (stages/readers/ntu.py) and native writer (stages/synth/ntu_writer.py).

Real samples and oracles are read from ../shared (samples/ntu, oracle/ntu); those tests skip
when it is absent. Everything else runs on files the writer synthesises.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.clip import ClipRecord
from stages.readers import ntu
from stages.readers.errors import ReaderError
from stages.readers.ntu import (
    BACKENDS,
    NtuFormatError,
    NtuNameError,
    class_name,
    filter_missing,
    is_two_person,
    list_samples,
    load_missing_list,
    ntu60_xsub_split,
    ntu60_xview_split,
    ntu120_xset_split,
    ntu120_xsub_split,
    ntu_split,
    parse_ntu_name,
    parse_skeleton_bytes,
    read_ntu,
    read_ntu_bytes,
)
from stages.synth.ntu_writer import (
    SynthBody,
    format_number,
    skeleton_bytes,
    synth_clip,
    synth_person,
    write_skeleton_file,
)

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"
SAMPLES = SHARED / "samples" / "ntu"
ORACLE = SHARED / "oracle" / "ntu"
SAMPLE_NAMES = ["S001C001P001R001A011", "S001C003P008R002A058", "S002C001P003R001A003", "S004C002P003R001A017"]
# sha256 of the shared samples, from shared/samples/PROVENANCE.md
SAMPLE_SHA256 = {
    "S001C001P001R001A011": "54715b180d7c12f7428915d8e7a6ae3e2529c7cfcd74072cae9354f097c5e760",
    "S001C003P008R002A058": "4457b11405bad9fe9a3c4e7952f0942c6182cb810d7eda776571a4508e066c25",
    "S002C001P003R001A003": "a2dddeabcd847f63ccff231bef71a2e48d296c97bbf94238ea216c9746efae66",
    "S004C002P003R001A017": "0239704c386f4f773a603b6bfba65a20f18cfe271f1742e4c98ab962bfd45416",
}
NAME = "S001C002P003R002A013"
ID_A, ID_B = 72057594037944734, 72057594037944735  # differ by 1: indistinguishable as float64
_expected = np.vectorize(lambda v: float(format_number(v)), otypes=[np.float64])

backends = pytest.mark.parametrize("backend", BACKENDS)


def _sample(name: str) -> Path:
    path = SAMPLES / f"{name}.skeleton"
    if not path.is_file():
        pytest.skip(f"{path} is not available (../shared/samples/ntu)")
    return path


def _read(data: bytes, backend: str | None = None, **kw) -> ClipRecord:
    return read_ntu_bytes(data, f"{NAME}.skeleton", backend=backend, **kw)


def _swap_bodies(frames: list[list[SynthBody]], which) -> list[list[SynthBody]]:
    return [list(reversed(b)) if i in which else list(b) for i, b in enumerate(frames)]


# -- writer format -------------------------------------------------------------------------------
def test_format_number_matches_the_samples_style():
    assert format_number(0.7201789) == "0.7201789"
    assert format_number(-7.257856e-05) == "-7.257856E-05"
    assert format_number(4.9375e-05) == "4.9375E-05"
    assert format_number(0.0001234) == "0.0001234"
    assert format_number(141.66) == "141.66"
    assert format_number(0.0) == format_number(-0.0) == "0"
    assert format_number(float("nan")) == "NaN"
    assert format_number(72057594037944738) == "72057594037944738"
    assert format_number(np.int64(2)) == "2"


def test_writer_layout_matches_the_real_files():
    data = skeleton_bytes(synth_clip(2, 2))
    lines = data.split(b"\r\n")
    assert lines[-1] == b"" and b"\n" not in data.replace(b"\r\n", b"")
    assert lines[0] == b"2" and lines[1] == b"2"
    assert [len(line.split()) for line in lines[2:29]] == [10, 1] + [12] * 25
    assert lines[3] == b"25"
    orient = [line.split()[7:11] for line in lines[4:29]]
    assert all(orient[j] == [b"0"] * 4 for j in (3, 15, 19, 21, 22, 23, 24))  # leaf joints


def test_writer_matches_real_sample_tokens():
    path = _sample(SAMPLE_NAMES[0])
    tokens = path.read_bytes().split()
    floats = [t for t in tokens if not re.fullmatch(rb"-?\d+", t)]
    assert floats and all(format_number(float(t)).encode() == t for t in floats)


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_writer_reproduces_real_files_byte_for_byte(name):
    data = _sample(name).read_bytes()
    f = parse_skeleton_bytes(data, name)
    frames = [[] for _ in range(f.n_frames)]
    for i in range(f.n_records):
        frames[f.frame[i]].append(SynthBody(
            body_id=int(f.body_id[i]), xyz=f.xyz[i], depth_xy=f.depth_xy[i], color_xy=f.color_xy[i],
            orientation=f.orientation[i], joint_tracking_state=f.joint_tracking_state[i],
            clipped_edges=f.clipped_edges[i], hand_left_confidence=f.hand_left_confidence[i],
            hand_left_state=f.hand_left_state[i], hand_right_confidence=f.hand_right_confidence[i],
            hand_right_state=f.hand_right_state[i], is_restricted=f.is_restricted[i], lean=tuple(f.lean[i]),
            tracking_state=f.tracking_state[i]))
    assert skeleton_bytes(frames, crlf=True) == data


# -- round trips for every quirk -----------------------------------------------------------------
@backends
@pytest.mark.parametrize("crlf", [True, False])
def test_round_trip_exact(backend, crlf):
    frames = synth_clip(6, 2, seed=3)
    data = skeleton_bytes(frames, crlf)
    assert (b"\r\n" in data) == crlf
    f = parse_skeleton_bytes(data, "x.skeleton", backend=backend)
    assert f.n_frames == 6 and f.body_counts.tolist() == [2] * 6 and f.n_records == 12
    bodies = [b for fr in frames for b in fr]
    np.testing.assert_array_equal(f.body_id, [b.body_id for b in bodies])
    np.testing.assert_array_equal(f.frame, np.repeat(np.arange(6), 2))
    np.testing.assert_array_equal(f.slot, [0, 1] * 6)
    np.testing.assert_array_equal(f.xyz, _expected(np.stack([b.xyz for b in bodies])))
    np.testing.assert_array_equal(f.xyz.astype(np.float32), np.stack([b.xyz for b in bodies]).astype(np.float32))
    np.testing.assert_array_equal(f.lean[:, 0], _expected([b.lean[0] for b in bodies]))
    assert (f.joint_tracking_state == 2).all() and (f.tracking_state == 2).all()
    assert (f.hand_left_state == 1).all() and (f.is_restricted == 0).all()
    assert (f.orientation[:, [3, 15, 19, 21, 22, 23, 24]] == 0).all()
    # what was read, written again, gives the same bytes: every field is read back exactly
    again = skeleton_bytes([[SynthBody(body_id=int(f.body_id[i]), xyz=f.xyz[i], depth_xy=f.depth_xy[i],
                                       color_xy=f.color_xy[i], orientation=f.orientation[i], lean=tuple(f.lean[i]))
                             for i in (2 * t, 2 * t + 1)] for t in range(6)], crlf)
    assert again == data


@backends
def test_lf_and_crlf_give_the_same_record(backend):
    frames = synth_clip(5, 1)
    a, b = _read(skeleton_bytes(frames, True), backend), _read(skeleton_bytes(frames, False), backend)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.provenance["digest"] != b.provenance["digest"]


@backends
def test_frames_with_no_body(backend):
    data = skeleton_bytes(synth_clip(8, 1), empty_frames=[0, 1, 5])
    f = parse_skeleton_bytes(data, "x", backend=backend)
    assert f.body_counts.tolist() == [0, 0, 1, 1, 1, 0, 1, 1]
    rec = _read(data, backend)
    assert rec.joints.shape == (1, 8, 25, 3)
    assert rec.valid[0].tolist() == [False, False, True, True, True, False, True, True]
    assert np.isnan(rec.joints[0, [0, 1, 5]]).all() and np.isfinite(rec.joints[0, 2]).all()
    assert (rec.channels["tracking_state"][0, 0] == 0).all() and (rec.channels["tracking_state"][0, 2] == 2).all()
    assert "3 frames list no body" in rec.provenance["notes"]


@backends
@pytest.mark.parametrize("first", [False, True])
def test_spurious_second_body_is_dropped_as_noise(backend, first):
    frames = synth_clip(30, 1, seed=2)
    data = skeleton_bytes(frames, spurious_frames=range(5, 25), spurious_id=ID_A, spurious_first=first)
    f = parse_skeleton_bytes(data, "x", backend=backend)
    assert f.body_counts.max() == 2
    rec = _read(data, backend)
    assert rec.actors == 1 and rec.valid.all()
    assert rec.source_meta["body_ids"] == [[frames[0][0].body_id]]
    assert any("noise" in n and str(ID_A) in n for n in rec.provenance["notes"])
    np.testing.assert_array_equal(rec.joints[0], np.stack([fr[0].xyz for fr in frames]).astype(np.float32))
    kept = _read(data, backend, drop_noise=False)
    assert kept.actors == 2 and kept.source_meta["body_ids"][1] == [ID_A]


def test_noise_rule_keeps_a_lone_flat_body():
    # a single body that looks like noise (e.g. someone lying down) is kept: nothing else remains
    flat = [[b] for b in synth_person(10, ID_A)]
    for (b,) in flat:
        b.xyz = b.xyz[:, [1, 0, 2]]  # swap x and y: wide and flat
    rec = _read(skeleton_bytes(flat))
    assert rec.actors == 1 and rec.source_meta["body_ids"] == [[ID_A]]


@backends
@pytest.mark.parametrize("kind", ["nan_rows", "zero_rows"])
def test_nan_and_zero_joint_rows_are_invalid_frames(backend, kind):
    frames = synth_clip(6, 2, seed=4)
    data = skeleton_bytes(frames, **{kind: [(2, 0, 7), (4, 1, 0), (4, 1, 24)]})
    f = parse_skeleton_bytes(data, "x", backend=backend)
    if kind == "nan_rows":
        assert np.isnan(f.joints[4, 7, :11]).all() and f.joint_tracking_state[4, 7] == 0
    else:
        assert (f.joints[9, 0] == 0).all() and (f.joints[9, 24] == 0).all()
    rec = _read(data, backend)
    who = {ids[0]: p for p, ids in enumerate(rec.source_meta["body_ids"])}
    p0, p1 = who[frames[0][0].body_id], who[frames[0][1].body_id]
    assert rec.valid[p0].tolist() == [True, True, False, True, True, True]
    assert rec.valid[p1].tolist() == [True, True, True, True, False, True]


@backends
def test_truncated_files_raise(backend):
    data = skeleton_bytes(synth_clip(2, 1), nan_rows=[(1, 0, 3)])
    ends = len(data.rstrip())
    for cut in list(range(0, 200)) + list(range(200, ends, 97)) + list(range(ends - 40, len(data))):
        cut_data = data[:cut]
        if cut >= ends:
            parse_skeleton_bytes(cut_data, "cut.skeleton", backend=backend)  # only whitespace is gone
            continue
        with pytest.raises(NtuFormatError, match=r"^cut\.skeleton: byte \d+ \(line \d+") as err:
            parse_skeleton_bytes(cut_data, "cut.skeleton", backend=backend)
        msg = str(err.value)
        # a cut inside a number can leave a shorter valid number; then only the count is short
        assert "truncated file" in msg or "non-numeric" in msg or "must be" in msg, msg
    with pytest.raises(NtuFormatError, match="truncated file"):
        parse_skeleton_bytes(skeleton_bytes(synth_clip(3, 1), truncate_at=5000), "t", backend=backend)


@backends
def test_body_id_tracking_survives_listing_order_swaps(backend):
    base = synth_clip(12, 2, seed=5)
    swapped = _swap_bodies(base, which={3, 4, 5, 9})
    data = skeleton_bytes(swapped)
    f = parse_skeleton_bytes(data, "x", backend=backend)
    # the official reader's slot 0 holds whoever is listed first: it changes person at frame 3
    slot0 = f.body_id[f.slot == 0]
    assert len(set(slot0.tolist())) == 2
    rec = _read(data, backend)
    assert rec.actors == 2 and rec.valid.all()
    for p, ids in enumerate(rec.source_meta["body_ids"]):
        assert len(ids) == 1
        k = [b.body_id for b in base[0]].index(ids[0])
        np.testing.assert_array_equal(rec.joints[p], np.stack([fr[k].xyz for fr in base]).astype(np.float32))


@backends
def test_main_actor_is_the_one_moving_most(backend):
    calm = synth_person(20, ID_A, seed=1, amplitude=0.02)
    lively = synth_person(20, ID_B, seed=2, amplitude=0.4, position=(-0.5, -0.1, 3.4))
    rec = _read(skeleton_bytes([[c, v] for c, v in zip(calm, lively)]), backend)
    assert rec.source_meta["body_ids"] == [[ID_B], [ID_A]]  # exact ids, although they differ by 1


def test_disjoint_tracks_of_one_person_merge():
    person = synth_person(20, ID_A)
    frames = [[b if t < 12 else SynthBody(**{**b.__dict__, "body_id": ID_B})] for t, b in enumerate(person)]
    data = skeleton_bytes(frames, empty_frames=[12])
    rec = _read(data)
    assert rec.actors == 1 and sorted(rec.source_meta["body_ids"][0]) == [ID_A, ID_B]
    assert rec.valid[0].sum() == 19
    split = _read(data, merge_disjoint=False)
    assert split.actors == 2


def test_third_body_and_duplicates_are_dropped_and_noted():
    people = [synth_person(10, 100 + k, seed=k, amplitude=0.4 / (k + 1), position=(0.8 - 0.8 * k, -0.1, 3.3))
              for k in range(3)]
    frames = [[p[t] for p in people] for t in range(10)]
    frames[4].append(frames[4][0])  # the same bodyID listed twice in a frame
    rec = _read(skeleton_bytes(frames))
    assert rec.actors == 2 and rec.source_meta["body_ids"] == [[100], [101]]
    notes = " ".join(rec.provenance["notes"])
    assert "beyond 2 actors: [102]" in notes and "listed twice" in notes


@backends
def test_files_without_bodies(backend):
    rec = _read(skeleton_bytes([[]] * 4), backend)
    assert rec.joints.shape == (0, 4, 25, 3) and rec.valid.shape == (0, 4)
    assert rec.channels["depth_xy"].shape == (0, 4, 25, 2)
    rec = _read(b"0\r\n", backend)
    assert rec.frames == 0 and rec.provenance["frame_range"] == [0, 0]


def test_read_ntu_record_fields(tmp_path):
    root = tmp_path / "raw"
    path = root / "nturgb+d_skeletons" / "S018C003P045R002A058.skeleton"
    data = write_skeleton_file(path, synth_clip(7, 2), crlf=True)
    rec = read_ntu(path, root=root)
    assert isinstance(rec, ClipRecord)
    assert rec.clip_id == "S018C003P045R002A058" and rec.source == "ntu_rgbd" and rec.skeleton == "ntu25"
    assert rec.frame == "kinect_camera" and rec.fps == 30.0
    assert rec.joints.dtype == np.float32 and rec.joints.shape == (2, 7, 25, 3) and rec.valid.all()
    assert {k: v.shape[-1] for k, v in rec.channels.items()} == {"depth_xy": 2, "color_xy": 2, "orientation": 4,
                                                                  "tracking_state": 1}
    assert rec.channels["tracking_state"].dtype == np.int8
    assert rec.labels == [{"space": "ntu120", "id": 58, "name": "handshaking"}]
    meta = rec.source_meta
    assert (meta["setup"], meta["camera"], meta["performer"], meta["replication"]) == (18, 3, 45, 2)
    assert meta["two_person"] and not meta["in_ntu60"]
    assert rec.provenance["path"] == "nturgb+d_skeletons/S018C003P045R002A058.skeleton"
    assert rec.provenance["digest"] == hashlib.sha256(data).hexdigest()
    assert rec.provenance["frame_range"] == [0, 7]
    assert read_ntu(path).provenance["path"] == "S018C003P045R002A058.skeleton"
    json.dumps(rec.metadata())  # JSON-compatible
    ClipRecord.from_record(rec.to_record()).validate()


def test_read_ntu_errors_name_the_path(tmp_path):
    path = tmp_path / "S001C002P003R002A013.skeleton"
    write_skeleton_file(path, synth_clip(3, 1), truncate_at=3000)
    for read in (read_ntu, ntu.parse_skeleton_file):
        with pytest.raises(NtuFormatError, match=r"^%s: byte 3000 \(line \d+, end of file\): truncated file: "
                                                 % re.escape(str(path))):
            read(path)


def test_read_ntu_refuses_a_bad_name(tmp_path):
    path = tmp_path / "S001C002P003R002.skeleton"
    write_skeleton_file(path, synth_clip(2, 1))
    with pytest.raises(NtuNameError, match=re.escape(str(path))):
        read_ntu(path)


# -- malformed content ---------------------------------------------------------------------------
def _good() -> bytes:
    return skeleton_bytes(synth_clip(3, 2, seed=9))


def _replace_token(data: bytes, index: int, new: bytes) -> tuple[bytes, int]:
    """Replace token ``index``; returns the new bytes and the token's byte offset."""
    spans = [m.span() for m in re.finditer(rb"\S+", data)]
    a, b = spans[index]
    return data[:a] + new + data[b:], a


# token indices in _good(): 0 frame count, 1 body count, 2 bodyID, 3-11 header, 12 joint count,
# 13.. joints (12 per line)
@pytest.mark.parametrize("index, token, reason", [
    (0, b"3.5", "frame count must be a non-negative integer"),
    (0, b"-1", "frame count must be a non-negative integer"),
    (1, b"nan", "body count must be a non-negative integer"),
    (1, b"2.0", "expected an integer, got b'2.0'"),
    (2, b"7.2e16", "expected an integer, got b'7.2e16'"),
    (2, b"99999999999999999999", "expected an integer"),
    (4, b"1.5", "handLeftConfidence must be an integer, got 1.5"),
    (12, b"24", "frame 0, body 0: wrong joint count 24 (expected 25)"),
    (12, b"25.5", "wrong joint count 25.5"),
    (20, b"abc", "non-numeric token b'abc'"),
    (20, b"1.2.3", "non-numeric token b'1.2.3'"),
    (20, b"0x10", "non-numeric token"),
    (20, b"1,5", "non-numeric token"),
    (20, b"\x00", "non-numeric token"),
    (24, b"3", "jointTrackingState must be 0, 1 or 2, got 3"),
    (24, b"inf", "jointTrackingState must be 0, 1 or 2, got inf"),
])
@backends
def test_malformed_tokens_name_file_offset_and_reason(backend, index, token, reason):
    data, offset = _replace_token(_good(), index, token)
    with pytest.raises(NtuFormatError) as err:
        parse_skeleton_bytes(data, "bad/S001C001P001R001A001.skeleton", backend=backend)
    msg = str(err.value)
    line = data.count(b"\n", 0, offset) + 1
    assert msg.startswith(f"bad/S001C001P001R001A001.skeleton: byte {offset} (line {line}): "), msg
    assert reason in msg, msg
    assert isinstance(err.value, ReaderError) and isinstance(err.value, ValueError)


@backends
def test_structural_errors(backend):
    good = _good()
    with pytest.raises(NtuFormatError, match=r"^e: byte 0 \(line 1, end of file\): truncated file: no frame count"):
        parse_skeleton_bytes(b"", "e", backend=backend)
    with pytest.raises(NtuFormatError, match=r"truncated file"):
        parse_skeleton_bytes(b" \r\n\t", "e", backend=backend)
    with pytest.raises(NtuFormatError, match=r"byte %d .*data after the last frame \(2 extra tokens\)" % len(good)):
        parse_skeleton_bytes(good + b"1 2\r\n", "e", backend=backend)
    with pytest.raises(NtuFormatError, match=r"the header says 99 frames"):
        parse_skeleton_bytes(b"99\r\n0\r\n", "e", backend=backend)
    one = skeleton_bytes(synth_clip(1, 2))
    with pytest.raises(NtuFormatError, match=r"end of file\): truncated file: frame 0 of 1, body 2 of 5: the body "
                                             r"header is cut"):
        parse_skeleton_bytes(_replace_token(one, 1, b"5")[0], "e", backend=backend)
    with pytest.raises(NtuFormatError, match=r"truncated file: frame 0 of 1, body 1 of 2: 3 of 25 joint lines"):
        parse_skeleton_bytes(b"\r\n".join(one.split(b"\r\n")[:34]), "e", backend=backend)  # 3 lines of body 1
    # a wrong joint count is reported even when the misread structure fails later
    data, offset = _replace_token(good, 12 + 311, b"26")
    with pytest.raises(NtuFormatError, match=r"byte %d .*frame 0, body 1: wrong joint count 26" % offset):
        parse_skeleton_bytes(data, "e", backend=backend)
    with pytest.raises(TypeError):
        parse_skeleton_bytes("3", "e", backend=backend)


def test_body_ids_are_exact_int64():
    big = 2 ** 62 + 12345
    frames = [[SynthBody(body_id=big, xyz=b.xyz), SynthBody(body_id=big + 1, xyz=b.xyz + 0.5)]
              for b in synth_person(3, 0)]
    for backend in BACKENDS:
        f = parse_skeleton_bytes(skeleton_bytes(frames), "x", backend=backend)
        assert f.body_id.dtype == np.int64 and f.body_id.tolist() == [big, big + 1] * 3


def test_unknown_backend():
    with pytest.raises(ValueError, match="unknown backend"):
        parse_skeleton_bytes(b"0", "x", backend="fortran")


# -- names, splits, lists ------------------------------------------------------------------------
def test_parse_ntu_name():
    n = parse_ntu_name("S001C002P003R002A013")
    assert (n.setup, n.camera, n.performer, n.replication, n.action) == (1, 2, 3, 2, 13)
    assert n.name == "S001C002P003R002A013" and n.in_ntu60 and not n.two_person
    assert parse_ntu_name("/data/nturgb+d_skeletons/S032C003P106R002A120.skeleton").action == 120
    assert parse_ntu_name(Path("S018C001P045R001A061.skeleton")).setup == 18


@pytest.mark.parametrize("bad", ["", "S001C002P003R002", "S001C002P003R002A013x", "s001c002p003r002a013",
                                 "S1C2P3R2A13", "S001C004P003R002A013", "S000C001P001R001A001",
                                 "S001C001P001R003A001", "S001C001P001R001A121", "S033C001P001R001A001",
                                 "S001C001P000R001A001", "S001C002P003R002A013.txt"])
def test_malformed_names(bad):
    with pytest.raises(NtuNameError) as err:
        parse_ntu_name(bad)
    assert str(err.value).startswith(f"{bad}: ") and isinstance(err.value, ValueError)


def test_splits():
    assert ntu60_xsub_split("S001C002P003R002A013") == "test"
    assert ntu60_xsub_split("S001C002P001R002A013") == "train"
    assert ntu60_xview_split("S001C001P001R001A001") == "test"
    assert ntu60_xview_split("S001C002P003R002A013") == ntu60_xview_split("S017C003P003R002A060") == "train"
    assert ntu120_xsub_split("S018C001P045R001A061") == "train"
    assert ntu120_xsub_split("S018C001P044R001A061") == "test"
    assert ntu120_xsub_split("S001C001P038R001A001") == "train"
    assert ntu120_xset_split("S018C001P044R001A061") == "train"
    assert ntu120_xset_split("S019C001P044R001A061") == "test"
    assert ntu_split(parse_ntu_name("S002C001P003R001A003"), "ntu120_xset") == "train"
    assert len(ntu.NTU60_XSUB_TRAIN_SUBJECTS) == 20 and len(ntu.NTU120_XSUB_TRAIN_SUBJECTS) == 53
    for protocol in ("ntu60_xsub", "ntu60_xview"):
        with pytest.raises(ValueError, match="not an NTU-60 sample"):
            ntu_split("S018C001P001R001A001", protocol)
        with pytest.raises(ValueError, match="not an NTU-60 sample"):
            ntu_split("S001C001P001R001A061", protocol)
    with pytest.raises(ValueError, match="unknown NTU split"):
        ntu_split(NAME, "ntu60_xset")


def test_classes():
    assert sorted(ntu.TWO_PERSON_ACTIONS) == list(range(50, 61)) + list(range(106, 121))
    assert is_two_person(58) and is_two_person(106) and not is_two_person(49) and not is_two_person(61)
    assert class_name(58) == "handshaking" and class_name(1) == "drink water"
    assert class_name(120) == "finger-guessing game (playing rock-paper-scissors)"
    assert len(ntu.CLASS_NAMES) == 120 and sorted(ntu.CLASS_NAMES) == list(range(1, 121))
    assert class_name(121) == "A121"  # outside the official list


def test_missing_lists(tmp_path):
    lst = tmp_path / "missing.txt"
    lst.write_text("302 of the captured samples ...\nIf you are working ...\n\nS001C002P005R002A008\r\n"
                   "S001C002P006R001A008\n\n")
    missing = load_missing_list(lst)
    assert missing == {"S001C002P005R002A008", "S001C002P006R001A008"}
    (tmp_path / "bad.txt").write_text("a\nb\n\nS001C002P005R002A008\nnot a name\n")
    with pytest.raises(NtuNameError, match=r"bad\.txt: line 5: "):
        load_missing_list(tmp_path / "bad.txt")
    (tmp_path / "short.txt").write_text("a\n")
    with pytest.raises(NtuNameError, match="truncated"):
        load_missing_list(tmp_path / "short.txt")
    root = tmp_path / "root"
    for name in ("S001C002P005R002A008", "S001C001P001R001A001", "S001C002P006R001A008"):
        write_skeleton_file(root / "sub" / f"{name}.skeleton", synth_clip(1, 1))
    (root / "README.txt").write_text("not a sample")
    assert list_samples(root, missing) == ["sub/S001C001P001R001A001.skeleton"]
    assert len(list_samples(root, missing, skip_missing=False)) == 3
    assert filter_missing(["a/S001C002P005R002A008.skeleton", "S001C001P001R001A001"], missing) == \
        ["S001C001P001R001A001"]
    assert len(filter_missing(["S001C002P005R002A008"], missing, skip_missing=False)) == 1


def test_official_missing_lists():
    ntu60, ntu120 = SAMPLES / "NTU_RGBD_samples_with_missing_skeletons.txt", \
        SAMPLES / "NTU_RGBD120_samples_with_missing_skeletons.txt"
    if not (ntu60.is_file() and ntu120.is_file()):
        pytest.skip("official missing-skeleton lists not available (../shared/samples/ntu)")
    a, b = load_missing_list(ntu60), load_missing_list(ntu120)
    assert len(a) == 302 and len(b) == 535 and a <= b  # sources.md §1.4
    assert not any(name in b for name in SAMPLE_NAMES)  # PROVENANCE.md: none of the samples is listed


# -- real samples vs the official reader's outputs -----------------------------------------------
def _official_layout(f: ntu.NtuFile, sl: slice) -> np.ndarray:
    """What txt2npy's _read_skeleton returns: slot b in frame t = the b-th body listed in t."""
    B = int(f.body_counts.max())
    fields = f.joints[:, :, sl]
    out = np.zeros((B, f.n_frames, 25, fields.shape[-1]))
    out[f.slot, f.frame] = fields
    return out


@backends
@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_real_samples_match_the_official_reader(backend, name):
    path = _sample(name)
    if not (ORACLE / f"{name}_skel.npy").is_file():
        pytest.skip("oracle not available (../shared/oracle/ntu)")
    data = path.read_bytes()
    f = parse_skeleton_bytes(data, str(path), backend=backend)
    skel = np.load(ORACLE / f"{name}_skel.npy")
    # every value: the same correctly rounded doubles as the official reader's float()
    np.testing.assert_array_equal(_official_layout(f, slice(0, 3)), skel)
    np.testing.assert_array_equal(_official_layout(f, slice(3, 5)), np.load(ORACLE / f"{name}_depth.npy"))
    np.testing.assert_array_equal(_official_layout(f, slice(5, 7)), np.load(ORACLE / f"{name}_rgb.npy"))
    nbodys = json.loads((ORACLE / f"{name}_nbodys.json").read_text())
    assert nbodys == f.body_counts[f.body_counts > 0].tolist()
    assert (f.body_id > 2 ** 53).all()

    rec = read_ntu(path, root=SAMPLES, backend=backend)
    assert rec.provenance["digest"] == SAMPLE_SHA256[name] and rec.provenance["path"] == path.name
    assert rec.valid.all() and rec.frames == skel.shape[1]
    if skel.shape[0] == 1:
        # single body: joints match exactly after float32 rounding
        np.testing.assert_array_equal(rec.joints, skel.astype(np.float32))
    else:
        # Two bodies (A058, handshaking). The official reader orders slots by per-frame listing
        # order, which is not a person identity (its caveat 1); we order actors by bodyID
        # tracks ranked by motion variance, so actor 0 need not be slot 0. In this file each
        # bodyID is listed at the same position in every frame, so each official slot is one
        # person: match actors to slots by bodyID and compare exactly after float32 rounding.
        assert rec.actors == 2
        for p, (body,) in enumerate(rec.source_meta["body_ids"]):
            slots = np.unique(f.slot[f.body_id == body])
            assert len(slots) == 1
            np.testing.assert_array_equal(rec.joints[p], skel[slots[0]].astype(np.float32))
        motion = [np.var(rec.joints[p].astype(np.float64), axis=0).sum() for p in range(2)]
        assert motion[0] >= motion[1]


# -- fuzzing -------------------------------------------------------------------------------------
_FUZZ_BASE = skeleton_bytes(synth_clip(3, 2, seed=11), empty_frames=[1], nan_rows=[(2, 0, 4)])
_TOKENS = [b"0", b"1", b"2", b"25", b"-1", b"nan", b"inf", b"abc", b"1e400", b"1.5", b"-", b".", b"+3",
           b"72057594037944738", b"1e5", b"\x00", b"\xff", b"0x1"]


@st.composite
def _mutated(draw, base: bytes):
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "delete", "insert", "replace", "eol"]))
        spans = [m.span() for m in re.finditer(rb"\S+", bytes(data))]
        if op == "truncate":
            data = data[:draw(st.integers(0, len(data)))]
        elif op == "flip" and data:
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        elif op in ("delete", "replace", "insert") and spans:
            a, b = spans[draw(st.integers(0, len(spans) - 1))]
            tok = draw(st.sampled_from(_TOKENS) | st.binary(min_size=1, max_size=4))
            if op == "delete":
                data = data[:a] + data[b:]
            elif op == "replace":
                data = data[:a] + tok + data[b:]
            else:
                data = data[:a] + tok + b" " + data[a:]
        elif op == "eol":
            data = bytearray(bytes(data).replace(b"\r\n", b"\n"))
    return bytes(data)


def _outcome(data: bytes, backend: str):
    try:
        return parse_skeleton_bytes(data, "fuzz/S001C001P001R001A001.skeleton", backend=backend)
    except NtuFormatError as e:
        assert str(e).startswith("fuzz/S001C001P001R001A001.skeleton: byte "), str(e)
        return str(e)


def _check_mutation(data: bytes) -> None:
    results = [_outcome(data, b) for b in BACKENDS]  # any other exception fails the test
    first = results[0]
    for other in results[1:]:  # the backends agree: the same error, or the same arrays
        if isinstance(first, str) or isinstance(other, str):
            assert first == other
        else:
            np.testing.assert_array_equal(first.joints, other.joints)
            np.testing.assert_array_equal(first.body_id, other.body_id)
    if not isinstance(first, str):
        read_ntu_bytes(data, f"{NAME}.skeleton")  # tracking never fails on what parses


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_mutated(_FUZZ_BASE))
def test_fuzz_synthetic_raises_only_ntu_format_error(data):
    _check_mutation(data)


def _real_base() -> bytes:
    path = SAMPLES / f"{SAMPLE_NAMES[1]}.skeleton"
    return path.read_bytes() if path.is_file() else b""


@pytest.mark.skipif(not (SAMPLES / f"{SAMPLE_NAMES[1]}.skeleton").is_file(),
                    reason="real samples not available (../shared/samples/ntu)")
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(_mutated(_real_base()))
def test_fuzz_real_file_raises_only_ntu_format_error(data):
    _check_mutation(data)
