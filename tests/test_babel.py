"""BABEL loader, segment table and cutting, on the real samples (../shared, skipped when absent),
hand-made documents, the synthetic writer and a fuzzer."""

from __future__ import annotations

import copy
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.clip import ClipRecord
from stages.readers.babel import (DEFAULT_FOLDERS, BabelFormatError, amass_clip_id, amass_rel_path,
                                  cut_segments, load_babel_json, load_featp_fps, load_label_index,
                                  segment_table, sequence_from_json, sequence_to_json, subset_categories,
                                  time_to_frame)
from stages.readers.errors import ReaderError
from stages.readers.paths import PathEscapeError
from stages.synth.babel_writer import CATEGORIES, synth_babel

SAMPLES = Path(__file__).resolve().parent.parent.parent / "shared" / "samples" / "babel"
EXTRA_VAL = "extra_val.json"
TEST_400 = "test_excerpt_first400.json"
TEST_NULL20 = "test_excerpt_frame_ann_null20.json"
# Key orders of the real files (checked on the samples in test_real_key_orders).
ENTRY_KEYS = {"dense": ["babel_sid", "url", "feat_p", "dur", "seq_ann", "frame_ann"],
              "extra": ["babel_sid", "url", "feat_p", "dur", "seq_anns", "frame_anns"]}
ANN_KEYS = ["babel_lid", "anntr_id", "mul_act", "labels"]
SEQ_LABEL_KEYS = ["raw_label", "proc_label", "seg_id", "act_cat"]
FRAME_LABEL_KEYS = SEQ_LABEL_KEYS + ["start_t", "end_t"]


def _sample(name: str) -> bytes:
    path = SAMPLES / name
    if not path.is_file():
        pytest.skip(f"{path} is not available (../shared/samples/babel)")
    return path.read_bytes()


@pytest.fixture(scope="module")
def fps_table() -> dict[str, float]:
    return load_featp_fps(_sample("featp_2_fps.json"), "featp_2_fps.json")


@pytest.fixture(scope="module")
def label_index() -> dict[str, int]:
    return load_label_index(_sample("action_label_2_idx.json"), "action_label_2_idx.json")


def _tables(name: str, fps_table: dict[str, float]):
    seqs = load_babel_json(_sample(name), name)
    out = []
    for seq in seqs:
        fps = fps_table[seq.feat_p]
        n = time_to_frame(seq.dur, fps)
        out.append((seq, fps, n, segment_table(seq, fps, n)))
    return out


def fake_record(clip_id: str, frames: int, fps: float, joints: int = 52, start: int = 0) -> ClipRecord:
    """A clip whose joints[..., 0] holds the source frame number, to check slicing."""
    t = np.arange(start, start + frames, dtype=np.float32)
    xyz = np.zeros((1, frames, joints, 3), np.float32)
    xyz[..., 0] = t[None, :, None]
    return ClipRecord(clip_id=clip_id, source="amass", fps=fps, skeleton="smplh52", joints=xyz,
                      valid=np.ones((1, frames), bool), frame="z_up", source_meta={"gender": "male"},
                      provenance={"path": f"{clip_id}.npz", "digest": "0" * 64, "frame_range": [start, start + frames],
                                  "notes": ["fake"]},
                      rotations=np.broadcast_to(np.eye(3, dtype=np.float32), (1, frames, joints, 3, 3)).copy(),
                      root=xyz[:, :, 0].copy(), channels={"dmpls": np.repeat(t[None, :, None], 8, axis=2),
                                                          "per_joint": xyz[..., :1].copy()}).validate()


# --- real samples ---------------------------------------------------------------------------------

def test_real_files_load():
    extra = load_babel_json(_sample(EXTRA_VAL), EXTRA_VAL)
    test400 = load_babel_json(_sample(TEST_400), TEST_400)
    null20 = load_babel_json(_sample(TEST_NULL20), TEST_NULL20)
    assert (len(extra), len(test400), len(null20)) == (2636, 400, 20)
    for seqs in (extra, test400, null20):
        assert [s.sid for s in seqs] == sorted(s.sid for s in seqs)
    assert {s.kind for s in extra} == {"extra"} and {s.kind for s in test400 + null20} == {"dense"}
    # sources.md §4.1 counts
    assert sum(not s.has_frame_ann for s in extra) == 2614
    seq_labels = [lab for s in extra for a in s.annotations if a.level == "seq" for lab in a.labels]
    assert len(seq_labels) == 4255 and sum(lab.act_cat is None for lab in seq_labels) == 1126
    assert max(len([a for a in s.annotations if a.level == "frame"]) for s in extra) == 4
    assert all(lab.labels_missing for s in test400 + null20 for a in s.annotations for lab in a.labels)
    assert all(s.has_frame_ann for s in test400) and not any(s.has_frame_ann for s in null20)
    first = next(s for s in test400 if s.sid == 9824)
    assert first.feat_p == "KIT/KIT/572/jump_left05_poses.npz" and first.dur == 4.9 and first.file == TEST_400


def test_real_key_orders():
    for name, kind in ((EXTRA_VAL, "extra"), (TEST_400, "dense")):
        doc = json.loads(_sample(name))
        for entry in doc.values():
            assert list(entry) == ENTRY_KEYS[kind]
            for key, value in list(entry.items())[4:]:
                for ann in (value if isinstance(value, list) else [value]) if value is not None else []:
                    assert list(ann) == ANN_KEYS
                    want = FRAME_LABEL_KEYS if key.startswith("frame") else SEQ_LABEL_KEYS
                    assert all(list(lab) == want for lab in ann["labels"])


def test_real_json_layout_round_trips():
    data = _sample(TEST_NULL20)
    assert json.dumps(json.loads(data), indent=2).encode() == data


def test_real_segment_tables(fps_table):
    clamped = Counter()
    for name in (EXTRA_VAL, TEST_400, TEST_NULL20):
        for seq, fps, n, rows in _tables(name, fps_table):
            assert rows == sorted(rows, key=lambda r: (r["start_frame"], r["end_frame"], r["level"], r["seg_id"]))
            n_labels = sum(len(a.labels) for a in seq.annotations)
            n_seq = sum(len(a.labels) for a in seq.annotations if a.level == "seq")
            assert len(rows) == n_labels + (0 if seq.has_frame_ann else n_seq)
            for r in rows:
                assert 0 <= r["start_frame"] <= r["end_frame"] <= n
                assert r["start_t"] <= r["end_t"] <= seq.dur and r["file"] == name and r["sid"] == seq.sid
                if r["clamped"]:
                    clamped[name] += 1
                    assert r["end_t"] == seq.dur and 0 < r["end_t_raw"] - seq.dur <= 0.004 + 1e-9
                    assert r["end_frame"] == n
                else:
                    assert r["end_t"] == r["end_t_raw"]
                if r["source"] == "seq_fallback":
                    assert not seq.has_frame_ann and r["level"] == "frame"
                    assert (r["start_frame"], r["end_frame"]) == (0, n)
                assert r["labels_missing"] == (name != EXTRA_VAL)
    assert clamped == {EXTRA_VAL: 15, TEST_400: 132}


def test_real_specific_rows(fps_table):
    seq, fps, n, rows = next(t for t in _tables(TEST_400, fps_table) if t[0].sid == 9824)
    assert (fps, n) == (100.0, 490)
    frame = [(r["start_frame"], r["end_frame"]) for r in rows if r["level"] == "frame"]
    assert frame == [(0, 123), (123, 200), (200, 250), (250, 312), (312, 490)]
    assert [r["source"] for r in rows if r["level"] == "seq"] == ["seq_ann", "seq_ann"]
    seq, fps, n, rows = next(t for t in _tables(EXTRA_VAL, fps_table) if t[0].sid == 11364)
    assert (fps, n, seq.dur) == (120.0, 648, 5.4)
    fallback = [r for r in rows if r["source"] == "seq_fallback"]
    assert sorted(r["raw_label"] for r in fallback) == ["place", "scoop", "turn", "walk", "walk"]
    assert [r["seg_id"] for r in fallback] == sorted(r["seg_id"] for r in fallback)
    assert all((r["start_frame"], r["end_frame"]) == (0, 648) for r in fallback)
    assert {r["act_cat"][0] for r in fallback} == {"walk", "fill", "place something", "turn"}


def test_real_label_index_and_fps(label_index, fps_table):
    assert len(label_index) == 150 and list(label_index)[:4] == ["walk", "stand", "hand movements", "turn"]
    assert sorted(label_index.values()) == list(range(150))
    assert [len(subset_categories(label_index, s)) for s in ("babel60", "babel120", "babel150")] == [60, 120, 150]
    assert len(fps_table) == 12660
    counts = Counter(fps_table.values())
    assert counts[120.0] == 7560 and counts[120.00004577636719] == 17 and counts[59.9999885559082] == 12
    # the synthetic index keeps the real relative frequency order
    assert sorted(CATEGORIES, key=label_index.__getitem__) == list(CATEGORIES)


def test_real_feat_p_paths():
    shorts = Counter()
    for name in (EXTRA_VAL, TEST_400):
        for seq in load_babel_json(_sample(name), name):
            short, folder, rest = seq.feat_p.split("/", 2)
            shorts[short] += 1
            assert seq.rel_path() == f"{folder}/{rest}"
            assert amass_rel_path(seq.feat_p, {short: "X/Y"}) == f"X/Y/{rest}"
    assert set(shorts) == set(DEFAULT_FOLDERS)


def test_cut_real_sequence(fps_table, label_index):
    seq, fps, n, rows = next(t for t in _tables(EXTRA_VAL, fps_table) if t[0].sid == 3182)
    rec = fake_record(amass_clip_id(seq.rel_path()), n, fps, joints=4)
    clips = cut_segments(rec, rows, label_index, "babel120")
    babel120 = subset_categories(label_index, "babel120")
    want = [r for r in rows if r["level"] == "frame" and r["end_frame"] > r["start_frame"]
            and any(c in babel120 for c in r["act_cat"] or ())]
    assert len(clips) == len(want) > 50
    assert len({c.clip_id for c in clips}) == len(clips)
    for clip in clips:
        meta = clip.source_meta["babel"]
        start, end = meta["frame_range"]
        assert clip.clip_id == f"CMU/32/32_12_poses#{meta['seg_id']}" and meta["sid"] == 3182
        np.testing.assert_array_equal(clip.joints[0, :, 0, 0], np.arange(start, end))
        np.testing.assert_array_equal(clip.channels["dmpls"][0, :, 0], np.arange(start, end))
        assert clip.provenance["frame_range"] == [start, end] and clip.fps == fps
        cats = [c for c in meta["act_cat"] if c in babel120]
        best = min(cats, key=babel120.__getitem__)
        assert clip.labels == [{"space": "babel120", "id": babel120[best], "name": best}]
        assert clip.captions == [{"text": meta["raw_label"], "start": 0.0, "end": (end - start) / fps}]
    babel60 = [c for c in clips if any(label_index.get(x, 999) < 60 for x in c.source_meta["babel"]["act_cat"])]
    assert [c.clip_id for c in cut_segments(rec, rows, label_index, "babel60")] == [c.clip_id for c in babel60]


def test_cut_real_subsets(fps_table, label_index):
    counts = Counter()
    for seq, fps, n, rows in _tables(EXTRA_VAL, fps_table)[:300]:
        rec = fake_record("clip", n, fps, joints=1)
        for subset in ("babel60", "babel120", "babel150"):
            counts[subset] += len(cut_segments(rec, rows, label_index, subset))
        counts["all"] += len(cut_segments(rec, rows, label_index, require_label=False))
    assert 0 < counts["babel60"] < counts["babel120"] < counts["babel150"] < counts["all"]


def test_cut_real_test_set_without_labels(fps_table, label_index):
    for name in (TEST_400, TEST_NULL20):
        for seq, fps, n, rows in _tables(name, fps_table)[:25]:
            rec = fake_record("clip", n, fps, joints=2)
            assert cut_segments(rec, rows, label_index) == []
            clips = cut_segments(rec, rows, label_index, require_label=False)
            assert len(clips) == sum(r["level"] == "frame" and r["end_frame"] > r["start_frame"] for r in rows) > 0
            assert all(c.labels == [] and c.captions == [] and c.source_meta["babel"]["labels_missing"]
                       for c in clips)


# --- hand-made documents ----------------------------------------------------------------------------

def _label(seg_id, raw="walk", cats=("walk",), times=None):
    lab = {"raw_label": raw, "proc_label": raw, "seg_id": seg_id, "act_cat": list(cats) if cats is not None else None}
    if times:
        lab["start_t"], lab["end_t"] = times
    return lab


def _ann(labels, annotator="a1"):
    return {"babel_lid": f"lid-{labels[0]['seg_id']}", "anntr_id": annotator, "mul_act": len(labels) > 1,
            "labels": labels}


def dense_doc():
    return {
        "12": {"babel_sid": 12, "url": "u12", "feat_p": "CMU/CMU/01/01_01_poses.npz", "dur": 2.0,
               "seq_ann": _ann([_label("s1"), _label("s2", "wave", ["wave", "hand movements"])]),
               "frame_ann": _ann([_label("f2", "wave", ["wave", "hand movements"], (1.0, 2.003)),
                                  _label("f1", "walk", ["walk"], (0, 1.2)),
                                  _label("f3", "misc", None, (0.5, 0.5))], "a2")},
        "3": {"babel_sid": 3, "url": "u3", "feat_p": "KIT/KIT/4/x_poses.npz", "dur": 1.5,
              "seq_ann": _ann([_label("s3", "stand", ["stand"])]), "frame_ann": None},
    }


def extra_doc():
    return {"7": {"babel_sid": 7, "url": "u7", "feat_p": "BMLrub/BioMotionLab_NTroje/rub001/a_poses.npz",
                  "dur": 1.0, "seq_anns": [_ann([_label("e1")], "a1"), _ann([_label("e2", "run", ["run"])], "a2")],
                  "frame_anns": None}}


def _load(doc, name="train.json"):
    return load_babel_json(json.dumps(doc, indent=2).encode(), name)


def test_handmade_dense_table():
    seqs = _load(dense_doc())
    assert [s.sid for s in seqs] == [3, 12]
    rows = segment_table(seqs[1], 100.0, 200)
    assert [(r["seg_id"], r["level"], r["source"], r["start_frame"], r["end_frame"]) for r in rows] == [
        ("f1", "frame", "frame_ann", 0, 120), ("s1", "seq", "seq_ann", 0, 200), ("s2", "seq", "seq_ann", 0, 200),
        ("f3", "frame", "frame_ann", 50, 50), ("f2", "frame", "frame_ann", 100, 200)]
    f2 = rows[-1]
    assert f2["clamped"] and f2["end_t"] == 2.0 and f2["end_t_raw"] == 2.003 and f2["annotator"] == "a2"
    assert rows[3]["act_cat"] is None and not rows[3]["labels_missing"]
    fallback = segment_table(seqs[0], 100.0, 150)
    assert [(r["seg_id"], r["source"], r["end_frame"]) for r in fallback] == [("s3", "seq_fallback", 150),
                                                                            ("s3", "seq_ann", 150)]
    assert segment_table(seqs[1], 100.0, 110)[-1]["start_frame"] == 100  # clipped to n_frames
    assert max(r["end_frame"] for r in segment_table(seqs[1], 100.0, 110)) == 110


def test_handmade_extra_fallback_per_annotator():
    (seq,) = _load(extra_doc(), "extra_train.json")
    assert seq.kind == "extra" and [a.key for a in seq.annotations] == ["seq_anns[0]", "seq_anns[1]"]
    rows = segment_table(seq, 120.0, 120)
    assert sorted((r["seg_id"], r["source"], r["annotator"]) for r in rows) == [
        ("e1", "seq_ann", "a1"), ("e1", "seq_fallback", "a1"), ("e2", "seq_ann", "a2"), ("e2", "seq_fallback", "a2")]
    assert seq.rel_path() == "BioMotionLab_NTroje/rub001/a_poses.npz"
    assert seq.rel_path({"BMLrub": "BMLrub"}) == "BMLrub/rub001/a_poses.npz"


def test_sequence_json_round_trip():
    for seq in _load(dense_doc()) + _load(extra_doc(), "extra_val.json"):
        doc = json.loads(json.dumps(sequence_to_json(seq)))
        assert sequence_from_json({**doc, "amass_clip": "x", "error": None}) == seq
    with pytest.raises(BabelFormatError, match="not a BABEL sequence document"):
        sequence_from_json({"sid": 1})


def test_time_to_frame_floor():
    assert 100 * 4.27 < 427 and time_to_frame(4.27, 100.0) == 427  # a real end_t (sid 129)
    assert 100 * 1.15 < 115 and time_to_frame(1.15, 100) == 115
    assert time_to_frame(2.0, 59.9999885559082) == 119 and time_to_frame(1.2349, 100) == 123
    with pytest.raises(ValueError):
        segment_table(_load(dense_doc())[0], 0.0, 10)


def test_unknown_keys_ignored():
    doc = dense_doc()
    doc["12"]["extra_field"] = {"anything": [1, None]}
    doc["12"]["frame_ann"]["labels"][0]["comment"] = float("nan")
    assert _load(doc)[1].annotations == _load(dense_doc())[1].annotations


@pytest.mark.parametrize("mutate, where", [
    (lambda d: d["12"]["frame_ann"]["labels"][0].__setitem__("end_t", float("nan")),
     "sid 12: frame_ann.labels[0].end_t: nan is not a finite number"),
    (lambda d: d["12"]["frame_ann"]["labels"][1].__setitem__("start_t", 1.3), "frame_ann.labels[1].end_t: end_t 1.2"),
    (lambda d: d["12"]["frame_ann"]["labels"][2].pop("start_t"), "frame_ann.labels[2].start_t: missing"),
    (lambda d: d["12"]["seq_ann"]["labels"][1]["act_cat"].__setitem__(1, 3),
     "seq_ann.labels[1].act_cat[1]: expected a string"),
    (lambda d: d["12"]["seq_ann"].__setitem__("mul_act", 1), "seq_ann.mul_act: expected true or false"),
    (lambda d: d["12"].__setitem__("dur", True), "sid 12: dur: expected a number, got a boolean"),
    (lambda d: d["12"].__setitem__("dur", -1), "sid 12: dur: -1 is negative"),
    (lambda d: d["3"].__setitem__("babel_sid", 4), "sid 3: babel_sid: 4 does not match"),
    (lambda d: d["3"].__setitem__("babel_sid", "3"), "sid 3: babel_sid: expected a non-negative integer"),
    (lambda d: d["3"].pop("frame_ann"), "sid 3: frame_ann: missing"),
    (lambda d: d["3"].__setitem__("seq_anns", None), "has both dense"),
    (lambda d: d["3"].__setitem__("seq_ann", [d["3"]["seq_ann"]]), "sid 3: seq_ann: expected an annotation object"),
    (lambda d: d["12"]["frame_ann"]["labels"][0].__setitem__("seg_id", "s1"), "repeats seq_ann.labels[0].seg_id"),
    (lambda d: d["12"]["frame_ann"]["labels"][0].__setitem__("seg_id", "../x"), "is not an id"),
    (lambda d: d["12"]["frame_ann"].__setitem__("labels", None), "frame_ann.labels: expected a list, got null"),
    (lambda d: d.__setitem__("9", []), "sid 9: (entry): expected an object, got a list"),
])
def test_errors_name_file_sid_and_key(mutate, where):
    doc = dense_doc()
    mutate(doc)
    with pytest.raises(BabelFormatError) as info:
        _load(doc, "val.json")
    assert str(info.value).startswith("val.json: ") and where in str(info.value)


def test_decode_errors_have_line_and_column():
    good = json.dumps(dense_doc(), indent=2).encode()
    with pytest.raises(BabelFormatError, match=r"^x.json: line 3 column 5 \(byte \d+\): invalid UTF-8"):
        load_babel_json(good.replace(b'"babel_sid"', b'\xff"babel_sid"', 1), "x.json")
    with pytest.raises(BabelFormatError, match=r"^x.json: line \d+ column \d+: invalid JSON"):
        load_babel_json(good[:-10], "x.json")
    with pytest.raises(BabelFormatError, match="duplicate key '3'"):
        load_babel_json(b'{"3": {}, "3": {}}', "x.json")
    with pytest.raises(BabelFormatError, match="expected a JSON object keyed by babel_sid, got a list"):
        load_babel_json(b"[]", "x.json")
    mixed = {**dense_doc(), **extra_doc()}
    with pytest.raises(BabelFormatError, match="mixes dense entries"):
        _load(mixed)
    assert load_babel_json(b"{}", "empty.json") == []


def test_label_index_and_fps_validation():
    assert load_label_index(b'{"b": 1, "a": 0}', "i.json") == {"a": 0, "b": 1}
    for bad, why in ((b'{"a": 0, "b": 0}', "also"), (b'{"a": 0, "b": 2}', "missing"), (b'{"a": true}', "integer"),
                     (b"[]", "non-empty"), (b"{}", "non-empty")):
        with pytest.raises(BabelFormatError, match=why):
            load_label_index(bad, "i.json")
    index = {f"c{i}": i for i in range(130)}
    assert list(subset_categories(index, "babel60")) == [f"c{i}" for i in range(60)]
    assert len(subset_categories(index, "babel120")) == 120 and len(subset_categories(index, "babel150")) == 130
    with pytest.raises(ValueError, match="unknown BABEL subset"):
        subset_categories(index, "babel90")
    assert load_featp_fps(b'{"a": 120, "b": 59.9999885559082}', "f.json") == {"a": 120.0, "b": 59.9999885559082}
    for bad in (b'{"a": 0}', b'{"a": "120"}', b'{"a": NaN}', b'{"a": Infinity}', b'{"a": true}'):
        with pytest.raises(BabelFormatError, match="key 'a'"):
            load_featp_fps(bad, "f.json")


# --- paths ------------------------------------------------------------------------------------------

def test_amass_rel_path():
    assert amass_rel_path("CMU/CMU/141/141_05_poses.npz") == "CMU/141/141_05_poses.npz"
    assert amass_rel_path("./CMU//CMU/141/141_05_poses.npz") == "CMU/141/141_05_poses.npz"
    assert amass_rel_path("Newset/New_set/s1/a.npz") == "New_set/s1/a.npz"  # unknown short names: dropped
    assert amass_rel_path("DFaust67/DFaust_67/50002/a_poses.npz", {"DFaust67": "DFaust"}) == "DFaust/50002/a_poses.npz"
    assert amass_rel_path("CMU/CMU/1/a.npz", {"KIT": "K"}) == "CMU/1/a.npz"
    assert amass_clip_id("CMU/141/141_05_poses.npz") == "CMU/141/141_05_poses"
    with pytest.raises(BabelFormatError, match="expected the AMASS folder 'BioMotionLab_NTroje'"):
        amass_rel_path("BMLrub/BMLrub/rub001/a.npz")
    with pytest.raises(BabelFormatError, match="short name"):
        amass_rel_path("CMU/a.npz", where="t.json: sid 1: feat_p")


@pytest.mark.parametrize("feat_p", ["CMU/../../etc/passwd", "../CMU/CMU/1/a.npz", "/CMU/CMU/1/a.npz",
                                    "CMU\\CMU\\1\\a.npz", "C:/CMU/1/a.npz", "", "CMU/CMU/1/\x00.npz"])
def test_path_refusal(feat_p):
    with pytest.raises(PathEscapeError, match="t.json: sid 1: feat_p") as info:
        amass_rel_path(feat_p, where="t.json: sid 1: feat_p")
    assert isinstance(info.value, ReaderError)


def test_folder_map_cannot_escape():
    for folder in ("../outside", "/abs", "a\\b"):
        with pytest.raises(PathEscapeError, match="folder_map"):
            amass_rel_path("CMU/CMU/1/a.npz", {"CMU": folder})


# --- cutting -----------------------------------------------------------------------------------------

def test_cut_rules():
    seq = _load(dense_doc())[1]
    rows = segment_table(seq, 100.0, 200)
    index = {"walk": 0, "hand movements": 2, "wave": 70}
    rec = fake_record("CMU/01/01_01_poses", 200, 100.0, joints=3)
    clips = cut_segments(rec, rows, index, "babel120")
    assert [c.clip_id for c in clips] == ["CMU/01/01_01_poses#f1", "CMU/01/01_01_poses#f2"]
    assert clips[1].labels == [{"space": "babel120", "id": 2, "name": "hand movements"}]  # lowest index wins
    assert clips[1].source_meta["babel"]["subset_categories"] == ["hand movements", "wave"]
    assert clips[1].source_meta["gender"] == "male" and clips[1].provenance["notes"][0] == "fake"
    assert clips[1].rotations.shape == (1, 100, 3, 3, 3) and clips[1].root.shape == (1, 100, 3)
    assert clips[1].channels["per_joint"].shape == (1, 100, 3, 1)
    assert cut_segments(rec, rows, {"wave": 70}, "babel60") == []
    assert [c.clip_id[-2:] for c in cut_segments(rec, rows, index, require_label=False)] == ["f1", "f2"]
    assert [c.clip_id[-2:] for c in cut_segments(rec, rows, index, min_frames=101)] == ["f1"]
    # f3 has zero frames: never cut
    assert all(not c.clip_id.endswith("f3") for c in cut_segments(rec, rows, index, require_label=False, min_frames=0))


def test_cut_partial_record_and_rate_mismatch():
    seq = _load(dense_doc())[1]
    rows = segment_table(seq, 100.0, 200)
    part = fake_record("clip", 60, 100.0, joints=2, start=90)  # holds source frames [90, 150)
    clips = cut_segments(part, rows, {"walk": 0, "hand movements": 1})
    assert [c.source_meta["babel"]["frame_range"] for c in clips] == [[90, 120], [100, 150]]
    np.testing.assert_array_equal(clips[1].joints[0, :, 0, 0], np.arange(100, 150))
    with pytest.raises(ValueError, match="frame rate"):
        cut_segments(fake_record("clip", 400, 200.0, joints=2), rows, {"walk": 0, "hand movements": 1})
    rec = fake_record("clip", 200, 100.0, joints=2)
    twice = cut_segments(rec, rows + [{**rows[0], "file": "extra_val.json"}], {"walk": 0})
    assert [(c.source_meta["babel"]["file"], c.source_meta["babel"]["also_in"]) for c in twice] == [
        ("extra_val.json", ["train.json"])]
    with pytest.raises(ValueError, match="twice with different content"):
        cut_segments(rec, rows + [{**rows[0], "file": "extra_val.json", "end_frame": 119}], {"walk": 0})


# --- synthetic writer ----------------------------------------------------------------------------------

CLIPS = [{"rel": f"{folder}/{i:02d}/{i:02d}_01_poses.npz", "fps": fps, "frames": frames, "dataset": folder,
          "action": action}
         for i, (folder, fps, frames, action) in enumerate([
             ("CMU", 120.0, 300, "walk"), ("BioMotionLab_NTroje", 120.00004577636719, 250, "jump"),
             ("KIT", 100.0, 410, "sit"), ("MPI_HDM05", 120.0, 500, "wave"), ("ACCAD", 59.9999885559082, 200, "throw"),
             ("CMU", 120.0, 333, "arm_raise"), ("Eyes_Japan_Dataset", 250.0, 1000, "walk"), ("KIT", 100.0, 403, "jump"),
             ("DFaust_67", 60.0, 120, "sit"), ("SSM_synced", 120.0, 180, "wave"), ("CMU", 120.0, 240, "throw"),
             ("TotalCapture", 60.0, 600, "walk"), ("KIT", 100.0, 350, "wave"), ("CMU", 120.0, 260, "jump"),
             ("HumanEva", 120.0, 480, "walk"), ("SFU", 120.0, 500, "sit")])]


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("babel")
    summary = synth_babel(root, CLIPS, seed=5)
    return root / "babel", summary


def test_synth_files_and_determinism(synth, tmp_path):
    folder, summary = synth
    release = folder / "babel_v1.0_release"
    assert summary["sequences"] == len(CLIPS) and sum(summary["files"][s] for s in ("train", "val", "test")) == 16
    assert summary["files"]["extra_train"] > 0 and summary["files"]["extra_val"] > 0
    again = synth_babel(tmp_path, list(reversed(CLIPS)), seed=5)
    assert again["files"] == summary["files"]
    for name in ("train", "val", "test", "extra_train", "extra_val"):
        data = (release / f"{name}.json").read_bytes()
        assert data == (tmp_path / "babel" / "babel_v1.0_release" / f"{name}.json").read_bytes()
        assert json.dumps(json.loads(data), indent=2).encode() == data and not data.endswith(b"\n")
    other = synth_babel(tmp_path / "other", CLIPS, seed=6)
    assert other["files"] == summary["files"]
    other_train = (tmp_path / "other" / "babel" / "babel_v1.0_release" / "train.json").read_bytes()
    assert other_train != (release / "train.json").read_bytes()


def test_synth_key_sets_and_types(synth):
    release = synth[0] / "babel_v1.0_release"
    for name in ("train", "val", "test", "extra_train", "extra_val"):
        kind = "extra" if name.startswith("extra") else "dense"
        for key, entry in json.loads((release / f"{name}.json").read_bytes()).items():
            assert list(entry) == ENTRY_KEYS[kind] and key == str(entry["babel_sid"])
            assert isinstance(entry["dur"], float) and isinstance(entry["url"], str)
            for field, value in list(entry.items())[4:]:
                if kind == "extra":
                    assert value is None or (isinstance(value, list) and value)
                for ann in (value if isinstance(value, list) else [value]) if value is not None else []:
                    assert list(ann) == ANN_KEYS and isinstance(ann["mul_act"], bool)
                    for lab in ann["labels"]:
                        assert list(lab) == (FRAME_LABEL_KEYS if field.startswith("frame") else SEQ_LABEL_KEYS)
                        for t in ("start_t", "end_t"):
                            if t in lab:
                                assert type(lab[t]) is (int if float(lab[t]).is_integer() else float)


def test_synth_quirks(synth):
    folder = synth[0]
    release = folder / "babel_v1.0_release"
    seqs = {n: load_babel_json((release / f"{n}.json").read_bytes(), f"{n}.json")
            for n in ("train", "val", "test", "extra_train", "extra_val")}
    dense = seqs["train"] + seqs["val"]
    assert any(not s.has_frame_ann for s in dense) and any(not s.has_frame_ann for s in seqs["test"])
    labels = [lab for s in dense for a in s.annotations for lab in a.labels]
    assert any(lab.act_cat is None for lab in labels) and not any(lab.labels_missing for lab in labels)
    assert all(lab.labels_missing for s in seqs["test"] for a in s.annotations for lab in a.labels)
    frame_anns = [a for s in dense + seqs["test"] for a in s.annotations if a.level == "frame"]
    excess = [lab.end_t - s.dur for s in dense for a in s.annotations for lab in a.labels if a.level == "frame"]
    assert 0 < max(excess) <= 0.004 + 1e-9
    spans = [[(lab.start_t, lab.end_t) for lab in a.labels] for a in frame_anns]
    assert all(sp != sorted(sp) for sp in spans)
    assert all(any(b[0] < a[1] for a, b in zip(sorted(sp), sorted(sp)[1:])) for sp in spans)  # overlaps
    assert any(s == e for sp in spans for s, e in sp)
    extra = seqs["extra_train"] + seqs["extra_val"]
    assert max(sum(a.level == "seq" for a in s.annotations) for s in extra) >= 2
    assert any(not s.has_frame_ann for s in extra) and any(s.has_frame_ann for s in extra)
    assert {s.sid for s in extra} <= {s.sid for s in dense}
    index = load_label_index((folder / "action_label_2_idx.json").read_bytes(), "action_label_2_idx.json")
    assert list(index) == list(CATEGORIES)
    cats = {c for lab in labels for c in lab.act_cat or ()}
    assert "transition" in cats and cats - {"transition"} <= set(index)


def test_synth_round_trip_cut(synth):
    folder = synth[0]
    fps_table = load_featp_fps((folder / "featp_2_fps.json").read_bytes(), "featp_2_fps.json")
    index = load_label_index((folder / "action_label_2_idx.json").read_bytes(), "action_label_2_idx.json")
    by_rel = {c["rel"]: c for c in CLIPS}
    assert {amass_rel_path(f) for f in fps_table} == set(by_rel)
    n_clips = 0
    for name in ("train", "val", "extra_train"):
        for seq in load_babel_json((folder / "babel_v1.0_release" / f"{name}.json").read_bytes(), name):
            clip = by_rel[seq.rel_path()]
            assert fps_table[seq.feat_p] == clip["fps"] and seq.dur == round(clip["frames"] / clip["fps"], 2)
            rows = segment_table(seq, clip["fps"], clip["frames"])
            assert any(r["source"] == ("frame_ann" if seq.has_frame_ann else "seq_fallback") for r in rows)
            rec = fake_record(amass_clip_id(seq.rel_path()), clip["frames"], clip["fps"], joints=2)
            for c in cut_segments(rec, rows, index, "babel60"):
                n_clips += 1
                s, e = c.source_meta["babel"]["frame_range"]
                assert c.frames == e - s >= 1 and c.labels[0]["name"] in c.source_meta["babel"]["act_cat"]
                np.testing.assert_array_equal(c.joints[0, :, 0, 0], np.arange(s, e))
    assert n_clips > 20


def test_synth_refuses_unknown_action(tmp_path):
    with pytest.raises(ValueError, match="no BABEL labels"):
        synth_babel(tmp_path, [{"rel": "CMU/1/a.npz", "fps": 120.0, "frames": 10, "action": "fly"}], 0)


# --- fuzz ---------------------------------------------------------------------------------------------

def _paths(obj, prefix=()):
    """Every (path) to a value inside the entries of ``obj``."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


def _parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


REPLACEMENTS = [None, True, 0, -1, 1.5, 10**6, "x", "", [], {}, ["walk"], float("nan"), float("inf"),
                -float("inf"), [None], {"a": 1}]
REQUIRED = {"babel_sid", "url", "feat_p", "dur", "seq_ann", "frame_ann", "seq_anns", "frame_anns", "babel_lid",
            "anntr_id", "mul_act", "labels", "raw_label", "proc_label", "seg_id", "act_cat", "start_t", "end_t"}


def _always_bad(value) -> bool:
    """No field of the format accepts these (non-finite numbers, a list of null, a keyless object)."""
    return (isinstance(value, float) and not math.isfinite(value)) or value == [None] or value == {"a": 1}


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["dense", "extra"]),
       op=st.sampled_from(["delete", "replace", "top", "truncate", "bad_utf8", "add_key"]),
       pick=st.integers(0, 10**6), value=st.sampled_from(REPLACEMENTS))
def test_fuzz_mutations(kind, op, pick, value):
    doc = dense_doc() if kind == "dense" else extra_doc()
    paths = list(_paths(doc))
    path = paths[pick % len(paths)]
    parent = _parent(doc, path)
    expect_ok = None  # True: must load; False: must fail; None: either
    if op == "delete":  # a required key must fail; a list element or a whole entry is harmless
        expect_ok = not (isinstance(parent, dict) and path[-1] in REQUIRED)
        parent.pop(path[-1])
    elif op == "replace":
        parent[path[-1]] = copy.deepcopy(value)
        expect_ok = False if _always_bad(value) else None
    elif op == "add_key":
        if isinstance(parent[path[-1]], dict):
            parent[path[-1]]["zz_unknown"] = [1, {"b": None}, float("nan")]
        expect_ok = True
    elif op == "top":
        doc, expect_ok = copy.deepcopy(value), value == {}
    data = json.dumps(doc, indent=2).encode()
    if op == "truncate":
        data, expect_ok = data[: pick % len(data)], False
    elif op == "bad_utf8":
        at = pick % (len(data) + 1)
        data, expect_ok = data[:at] + b"\xc3\x28" + data[at:], False
    try:
        seqs = load_babel_json(data, "fuzz.json")
    except BabelFormatError as exc:
        assert expect_ok is not True, f"refused a valid document ({op} at {path}): {exc}"
        assert str(exc).startswith("fuzz.json: ")
        return
    assert expect_ok is not False, f"accepted a broken document ({op} at {path})"
    for seq in seqs:
        assert seq.file == "fuzz.json"
        segment_table(seq, 120.0, time_to_frame(seq.dur, 120.0))


def _mutants(doc):
    """(description, mutated document, expectation) for every single delete and replacement."""
    for path in _paths(doc):
        mutant = copy.deepcopy(doc)
        parent = _parent(mutant, path)
        parent.pop(path[-1])
        yield f"delete {path}", mutant, not (isinstance(parent, dict) and path[-1] in REQUIRED)
        for value in REPLACEMENTS:
            mutant = copy.deepcopy(doc)
            _parent(mutant, path)[path[-1]] = copy.deepcopy(value)
            yield f"{path} = {value!r}", mutant, False if _always_bad(value) else None


def test_every_single_mutation():
    """Exhaustive companion of the fuzzer: each key deleted, each value replaced by each candidate."""
    outcomes = Counter()
    for doc in (dense_doc(), extra_doc()):
        for what, mutant, expect_ok in _mutants(doc):
            try:
                load_babel_json(json.dumps(mutant).encode(), "m.json")
                outcomes["ok"] += 1
                assert expect_ok is not False, f"accepted: {what}"
            except BabelFormatError:
                outcomes["refused"] += 1
                assert expect_ok is not True, f"refused: {what}"
    assert outcomes["ok"] > 100 and outcomes["refused"] > 500
