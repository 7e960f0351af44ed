"""HumanML3D export: write -> validate round trip, byte determinism, every validator check on a
deliberately broken export, atomic publishing, writer input checks, and the caption tagger.

The released HumanML3D sample (../shared/samples/humanml3d) is used when ../shared exists: the
writer must reproduce its bytes. Those tests skip otherwise.
"""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.export import hml3d
from stages.export.hml3d import (EXPORT_ENTRIES, HML3DExportError, Problem, format_problems, validate_hml3d,
                                 write_hml3d)
from stages.export.tagger import _spacy_nlp, tagger_name, tokenize_caption
from stages.readers.humanml3d import parse_split_file, parse_text_file

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
SAMPLES = SHARED / "samples" / "humanml3d"
README_CAPTION = "a man kicks something or someone with his left leg."
README_TOKENS = ("a/DET man/NOUN kick/VERB something/PRON or/CCONJ someone/PRON with/ADP his/DET left/ADJ "
                 "leg/NOUN").split()
README_LINE = f"{README_CAPTION}#{' '.join(README_TOKENS)}#0.0#0.0"
TOKEN_RE = re.compile(r"[^\s/#]+/[A-Z]+")
# Whether spaCy and its model are installed, found without the tagger's own loader (_spacy_nlp), so
# that a loader that wrongly says "not installed" fails the spaCy test instead of skipping it.
SPACY_INSTALLED = all(importlib.util.find_spec(m) is not None for m in ("spacy", "en_core_web_sm"))


def _need(*paths: Path) -> None:
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} is absent (../shared)")


def _clip(clip_id: str, frames: int, seed: int, captions=None, tokens=None) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "id": clip_id,
        "features": rng.normal(size=(frames, 263)).astype(np.float32),
        "joints": rng.normal(size=(frames, 22, 3)).astype(np.float32),
        "captions": captions if captions is not None else [
            {"text": "a person walks forward and turns left.", "start": 0.0, "end": 0.0},
            {"text": "someone jumps", "start": 0.5, "end": 2.75}],
        "tokens": tokens,
    }


def _dataset() -> tuple[list[dict], dict[str, list[str]]]:
    """Eight clips (four originals with mirrors), unsorted on purpose; all lengths valid."""
    lengths = {"000003": 60, "000000": 40, "000002": 199, "000001": 120}
    clips = []
    for n, (clip_id, frames) in enumerate(lengths.items()):
        captions = None
        if frames == 40:  # a window starting at 0.5 s would be 30 frames: dropped by the loaders
            captions = [{"text": "a person squats.", "start": 0.0, "end": 0.0},
                        {"text": "someone jumps", "start": 0.0, "end": 2.0}]
        clips.append(_clip(clip_id, frames, 2 * n, captions=captions))
        clips.append(_clip("M" + clip_id, frames, 2 * n + 1, captions=captions,
                           tokens=[None, ["someone/PRON", "jump/VERB"]]))
    splits = {"train": ["M000003", "000003", "000000", "M000000"], "val": ["000002", "M000002"],
              "test": ["M000001", "000001"]}
    return clips, splits


def _write(out: Path, **kw) -> dict:
    clips, splits = _dataset()
    rng = np.random.default_rng(99)
    return write_hml3d(out, clips, rng.normal(size=263), rng.uniform(0.1, 1.0, size=263), splits, **kw)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture()
def export(tmp_path) -> Path:
    out = tmp_path / "HumanML3D"
    _write(out)
    return out


# --- round trip and layout -------------------------------------------------------------------

def test_round_trip_has_no_problems(export):
    assert validate_hml3d(export) == []
    assert format_problems([]) == "no problems"


def test_layout_is_exactly_the_release_layout(export):
    clips, _ = _dataset()
    ids = sorted(c["id"] for c in clips)
    expected = {"Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "train_val.txt", "all.txt"}
    for i in ids:
        expected |= {f"new_joint_vecs/{i}.npy", f"new_joints/{i}.npy", f"texts/{i}.txt"}
    assert set(_tree(export)) == expected
    assert set(os.listdir(export)) == EXPORT_ENTRIES
    assert not list(export.parent.glob("*.hml3d-*"))


def test_arrays_and_stats_are_float32_c_order(export):
    clips, _ = _dataset()
    for clip in clips:
        vecs = np.load(export / "new_joint_vecs" / f"{clip['id']}.npy", allow_pickle=False)
        joints = np.load(export / "new_joints" / f"{clip['id']}.npy", allow_pickle=False)
        assert vecs.dtype == joints.dtype == np.float32 and vecs.flags.c_contiguous
        np.testing.assert_array_equal(vecs, clip["features"])
        np.testing.assert_array_equal(joints, clip["joints"])
    for name in ("Mean.npy", "Std.npy"):
        arr = np.load(export / name)
        assert arr.shape == (263,) and arr.dtype == np.float32


def test_split_files_sorted_with_unions(export):
    read = {n: (export / f"{n}.txt").read_text() for n in ("train", "val", "test", "train_val", "all")}
    assert read["train"] == "000000\n000003\nM000000\nM000003\n"
    assert read["val"] == "000002\nM000002\n"
    assert read["test"] == "000001\nM000001\n"
    ids = {n: parse_split_file(text.encode(), n) for n, text in read.items()}
    assert ids["train_val"] == sorted(ids["train"] + ids["val"])
    assert ids["all"] == sorted(ids["train"] + ids["val"] + ids["test"])


def test_text_lines_format(export):
    lines = (export / "texts" / "000003.txt").read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 3  # two captions, "\n" endings, final newline
    first, second = (line.decode() for line in lines[:2])
    assert first.endswith("#0.0#0.0") and first.startswith("a person walks forward and turns left.#")
    assert second.endswith("#0.5#2.75")
    parsed = parse_text_file((export / "texts" / "000003.txt").read_bytes(), "texts/000003.txt")
    assert [(p.start, p.end) for p in parsed] == [(0.0, 0.0), (0.5, 2.75)]
    assert all(TOKEN_RE.fullmatch(t) for p in parsed for t in p.tokens)
    # given tokens are written verbatim, None entries are tagged
    mirror = (export / "texts" / "M000003.txt").read_text().splitlines()
    assert mirror[1] == "someone jumps#someone/PRON jump/VERB#0.5#2.75"
    assert mirror[0].split("#")[1] == " ".join(tokenize_caption("a person walks forward and turns left."))


def test_summary(tmp_path):
    summary = _write(tmp_path / "out")
    assert summary["clips"] == 8 and summary["mirrors"] == 4 and summary["unlisted"] == 0
    assert summary["captions"] == 16
    assert summary["frames"] == 2 * (60 + 40 + 199 + 120)
    assert summary["splits"] == {"train": 4, "val": 2, "test": 2, "train_val": 6, "all": 8}
    tree = _tree(tmp_path / "out")
    assert summary["files"] == len(tree) == 31
    assert summary["bytes"] == sum(len(b) for b in tree.values())
    assert summary["tagger"] == tagger_name()


def test_bytes_are_deterministic(tmp_path):
    s1, s2 = _write(tmp_path / "a"), _write(tmp_path / "b")
    assert s1 == s2
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b")


def test_real_sample_bytes_reproduced(tmp_path):
    files = {n: SAMPLES / n for n in ("new_joint_vecs_012314.npy", "new_joints_012314.npy", "Mean.npy", "Std.npy")}
    _need(*files.values())
    arrays = {n: np.load(p) for n, p in files.items()}
    clip = {"id": "012314", "features": arrays["new_joint_vecs_012314.npy"],
            "joints": arrays["new_joints_012314.npy"],
            "captions": [{"text": README_CAPTION, "start": 0.0, "end": 0.0}], "tokens": [README_TOKENS]}
    out = tmp_path / "out"
    write_hml3d(out, [clip], arrays["Mean.npy"], arrays["Std.npy"], {"train": ["012314"], "val": [], "test": []})
    assert (out / "new_joint_vecs" / "012314.npy").read_bytes() == files["new_joint_vecs_012314.npy"].read_bytes()
    assert (out / "new_joints" / "012314.npy").read_bytes() == files["new_joints_012314.npy"].read_bytes()
    assert (out / "Mean.npy").read_bytes() == files["Mean.npy"].read_bytes()
    assert (out / "Std.npy").read_bytes() == files["Std.npy"].read_bytes()
    assert (out / "texts" / "012314.txt").read_text() == README_LINE + "\n"
    assert validate_hml3d(out) == []  # 170 frames: inside [40, 200)


# --- validator: every check on a broken export ------------------------------------------------

def _save(path: Path, arr) -> None:
    with open(path, "wb") as fh:
        np.save(fh, np.asarray(arr), allow_pickle=False)


def _vec(frames: int, dtype=np.float32) -> np.ndarray:
    return np.zeros((frames, 263), dtype=dtype)


def _break_all(root: Path) -> list[tuple[str, str, str]]:
    """Break the export in many independent ways; the (path, kind, detail fragment) expected."""
    texts = root / "texts"
    (root / "new_joints" / "000003.npy").unlink()
    _save(root / "new_joint_vecs" / "M000003.npy", np.zeros((60, 262), np.float32))
    _save(root / "new_joints" / "M000000.npy", np.zeros((40, 22, 3), np.float64))
    bad = _vec(199)
    bad[5, 7] = np.nan
    _save(root / "new_joint_vecs" / "000002.npy", bad)
    _save(root / "new_joints" / "M000002.npy", np.zeros((198, 22, 3), np.float32))
    (root / "new_joint_vecs" / "M000001.npy").write_bytes(b"\x93NUMPY truncated")
    (texts / "000000.txt").write_text(
        "a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n"
        "only two fields#x/NOUN\n"
        "bad token#walk#0.0#0.0\n"
        "a #hash caption#a/DET#0.0#0.0\n"
        "\n"
        "no tokens##0.0#0.0\n"
        "backwards#a/DET#3.0#1.0\n"
        "too short#a/DET#0.0#1.5\n")
    (texts / "000001.txt").write_text("only a window#a/DET#0.0#1.0\n")
    (texts / "M000000.txt").unlink()
    (texts / "M000002.txt").write_bytes(b"caf\xe9#x/NOUN#0.0#0.0\n")
    (root / "train.txt").write_text("000003\n000000\nM000000\nM000003\n000003\n")  # unsorted, duplicate
    (root / "val.txt").write_text("000002\nM000002\n000001\n../etc\n")  # 000001 also in test
    (root / "test.txt").write_text("000001\nM000001\nM000007\n\n")  # mirror without original, blank
    (root / "train_val.txt").write_text("000000\n000003\nM000000\nM000003\n")  # lacks the val ids
    (root / "all.txt").unlink()
    _save(root / "Std.npy", np.concatenate([np.zeros(1, np.float32), np.ones(262, np.float32)]))
    _save(root / "Mean.npy", np.zeros(262, np.float32))
    _save(root / "new_joint_vecs" / "000009.npy", _vec(50))
    (root / "notes.md").write_text("x")
    (texts / "readme.txt").write_text("x")
    return [
        ("new_joints/000003.npy", "missing", "absent"),
        ("new_joint_vecs/M000003.npy", "shape", "(60, 262)"),
        ("new_joints/M000000.npy", "dtype", "float64"),
        ("new_joint_vecs/000002.npy", "nonfinite", "1 NaN"),
        ("new_joints/M000002.npy", "shape", "198 frames"),
        ("new_joint_vecs/M000001.npy", "unreadable", "np.load"),
        ("texts/000000.txt", "text", "line 2: 1 '#'"),
        ("texts/000000.txt", "text", "line 3: token 'walk'"),
        ("texts/000000.txt", "text", "line 4: 4 '#'"),
        ("texts/000000.txt", "text", "line 5: blank"),
        ("texts/000000.txt", "text", "line 6: no tokens"),
        ("texts/000000.txt", "text", "line 7: end"),
        ("texts/000000.txt", "dropped-by-loader", "line 8: window"),
        ("texts/000001.txt", "dropped-by-loader", "line 1: window"),
        ("texts/000001.txt", "dropped-by-loader", "no caption survives"),
        ("texts/M000000.txt", "missing", "absent"),
        ("texts/M000002.txt", "unreadable", "UTF-8"),
        ("train.txt", "split", "not sorted"),
        ("train.txt", "split", "line 5: id 000003 repeats line 1"),
        ("test.txt", "split", "id 000001 is also in val.txt"),
        ("val.txt", "split", "line 4: '../etc'"),
        ("test.txt", "split", "mirror M000007: its original 000007 is in no split"),
        ("test.txt", "split", "line 4: blank"),
        ("train_val.txt", "split", "id 000002 of train + val is missing"),
        ("all.txt", "missing", "absent"),
        ("Std.npy", "stats", "1 dimension(s) <= 0"),
        ("Mean.npy", "shape", "(262,)"),
        ("new_joint_vecs/000009.npy", "unlisted", "no split"),
        ("notes.md", "layout", "not part"),
        ("texts/readme.txt", "layout", "not <id>.txt"),
        ("new_joint_vecs/M000007.npy", "missing", "absent"),
    ]


def test_every_problem_reported_together(export):
    expected = _break_all(export)
    problems = validate_hml3d(export)
    assert problems == sorted(problems) and len(set(problems)) == len(problems)
    for path, what, fragment in expected:
        hits = [p for p in problems if p.path == path and p.what == what and fragment in p.detail]
        assert hits, f"no {what} problem for {path} containing {fragment!r}:\n{format_problems(problems)}"
    assert {p.what for p in problems} >= {"missing", "shape", "dtype", "nonfinite", "unreadable", "text",
                                          "dropped-by-loader", "split", "stats", "unlisted", "layout"}
    assert validate_hml3d(export) == problems  # deterministic
    report = format_problems(problems)
    assert report.splitlines()[0].startswith(f"{len(problems)} problem(s): ")
    assert len(report.splitlines()) == len(problems) + 1


def _only(root: Path) -> list[tuple[str, str]]:
    return [(p.path, p.what) for p in validate_hml3d(root)]


@pytest.mark.parametrize("frames, flagged", [(39, True), (40, False), (199, False), (200, True)])
def test_length_bounds(tmp_path, frames, flagged):
    # Whole-clip caption only, so the sub-window rule stays out of the way.
    clip = _clip("000000", frames, 0, captions=[{"text": "a person waves", "start": 0.0, "end": 0.0}])
    write_hml3d(tmp_path / "o", [clip], np.zeros(263), np.ones(263), {"train": ["000000"], "val": [], "test": []})
    assert _only(tmp_path / "o") == ([("new_joint_vecs/000000.npy", "length")] if flagged else [])


@pytest.mark.parametrize("start, end, frames, kept", [
    (0.0, 2.0, 100, True),     # frames [0:40] -> 40, kept
    (0.0, 1.99, 100, False),   # int(39.8) = 39 -> dropped
    (1.0, 10.95, 250, True),   # [20:219] -> 199, kept
    (1.0, 11.0, 250, False),   # [20:220] -> 200: `len(n_motion) >= 200` drops it
    (0.5, 20.0, 100, True),    # [10:400] clipped to the motion -> 90, kept
    (2.0, 2.0, 100, False),    # empty window
])
def test_sub_caption_windows(tmp_path, start, end, frames, kept):
    captions = [{"text": "a person waves", "start": 0.0, "end": 0.0}, {"text": "waves", "start": start, "end": end}]
    clip = _clip("000000", frames, 0, captions=captions)
    write_hml3d(tmp_path / "o", [clip], np.zeros(263), np.ones(263), {"train": ["000000"], "val": [], "test": []})
    dropped = [p for p in validate_hml3d(tmp_path / "o") if p.what == "dropped-by-loader"]
    assert len(dropped) == (0 if kept else 1), dropped


def test_nan_times_read_as_the_loaders_do(export):
    (export / "texts" / "000003.txt").write_text("whole clip#a/DET#nan#nan\nfrom the start#a/DET#nan#2.5\n")
    assert validate_hml3d(export) == []  # nan#nan = whole clip; nan#2.5 = frames [0:50] of 60


def test_mirror_in_other_split_and_frame_mismatch(export):
    (export / "train.txt").write_text("000000\n000003\nM000000\n")
    (export / "val.txt").write_text("000002\nM000002\nM000003\n")
    (export / "train_val.txt").write_text("000000\n000002\n000003\nM000000\nM000002\nM000003\n")
    _save(export / "new_joint_vecs" / "M000002.npy", _vec(150))
    _save(export / "new_joints" / "M000002.npy", np.zeros((150, 22, 3), np.float32))
    got = validate_hml3d(export)
    assert [(p.path, p.what) for p in got] == [("new_joint_vecs/M000002.npy", "mirror"), ("val.txt", "split")]
    assert "original 000003 in train.txt" in got[1].detail


def test_missing_export_folder(tmp_path):
    assert validate_hml3d(tmp_path / "nope") == [Problem(".", "missing", f"{tmp_path / 'nope'} is not a folder")]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(text=st.binary(max_size=200), split=st.binary(max_size=80))
def test_fuzzed_text_and_split_files_never_crash(export, text, split):
    (export / "texts" / "000003.txt").write_bytes(text)
    (export / "val.txt").write_bytes(split)
    problems = validate_hml3d(export)
    assert problems == sorted(problems)
    assert all(isinstance(p, Problem) and p.what for p in problems)


# --- writer: target folder, atomicity, input checks -------------------------------------------

def test_refuses_foreign_non_empty_folder(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    for overwrite in (False, True):
        with pytest.raises(HML3DExportError, match="not empty nor a previous"):
            _write(out, overwrite=overwrite)
    assert _tree(out) == {"precious.txt": b"keep me"}


def test_empty_folder_is_fine_and_previous_export_needs_overwrite(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _write(out)
    before = _tree(out)
    with pytest.raises(HML3DExportError, match="overwrite=True"):
        _write(out)
    assert _tree(out) == before
    clip = _clip("000005", 50, 7)
    write_hml3d(out, [clip], np.zeros(263), np.ones(263), {"train": [], "val": [], "test": ["000005"]},
                overwrite=True)
    assert (out / "all.txt").read_text() == "000005\n"
    assert not (out / "texts" / "000003.txt").exists()  # replaced, not merged
    assert validate_hml3d(out) == []
    assert sorted(os.listdir(tmp_path)) == ["out"]


def _failing_after(monkeypatch, calls: int):
    real = hml3d._save_array
    count = {"n": 0}

    def save(path, arr):
        count["n"] += 1
        if count["n"] > calls:
            raise OSError(28, "No space left on device (simulated)")
        return real(path, arr)

    monkeypatch.setattr(hml3d, "_save_array", save)


def test_failure_mid_write_leaves_nothing(tmp_path, monkeypatch):
    _failing_after(monkeypatch, 5)
    with pytest.raises(OSError, match="simulated"):
        _write(tmp_path / "out")
    assert os.listdir(tmp_path) == []


def test_failure_mid_write_keeps_previous_export(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _write(out)
    before = _tree(out)
    _failing_after(monkeypatch, 7)
    with pytest.raises(OSError, match="simulated"):
        _write(out, overwrite=True)
    assert _tree(out) == before and os.listdir(tmp_path) == ["out"]


def test_failed_swap_restores_previous_export(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _write(out)
    before = _tree(out)
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) == 2:  # moving the new export into place
            raise OSError("simulated rename failure")
        return real(src, dst)

    monkeypatch.setattr(hml3d.os, "replace", replace)
    with pytest.raises(OSError, match="simulated"):
        _write(out, overwrite=True)
    assert calls[:2] == [("out", "out.hml3d-old"), ("out.hml3d-partial", "out")]
    assert _tree(out) == before and os.listdir(tmp_path) == ["out"]


def test_leftover_partial_folder_is_cleared(tmp_path):
    (tmp_path / "out.hml3d-partial" / "texts").mkdir(parents=True)
    (tmp_path / "out.hml3d-partial" / "texts" / "000001.txt").write_text("half")
    _write(tmp_path / "out")
    assert sorted(os.listdir(tmp_path)) == ["out"]
    (tmp_path / "other.hml3d-partial").mkdir()
    (tmp_path / "other.hml3d-partial" / "mine.doc").write_text("x")
    with pytest.raises(HML3DExportError, match="not a leftover"):
        _write(tmp_path / "other")


def _bad(field: str, value):
    def edit(clips, splits):
        clips[0] = dict(clips[0], **{field: value})
    return edit


def _nan_features(clips, splits):
    clips[2]["features"][3, 4] = np.nan  # a later clip: earlier clips are already written


def _edit_splits(**changes):
    def edit(clips, splits):
        splits.update(changes)
    return edit


@pytest.mark.parametrize("edit, message", [
    (_bad("id", "12a"), "not a HumanML3D id"),
    (_bad("id", "000000"), "given twice"),
    (_bad("features", np.zeros((60, 262), np.float32)), r"expected \(T, 263\)"),
    (_bad("features", np.zeros((0, 263), np.float32)), r"expected \(T, 263\)"),
    (_bad("features", np.zeros((60, 263), np.int64)), "not a floating type"),
    (_nan_features, "NaN or infinite"),
    (_bad("features", np.full((60, 263), 1e39)), "NaN or infinite"),
    (_bad("joints", np.zeros((59, 22, 3), np.float32)), "joints have 59 frames"),
    (_bad("captions", []), "no captions"),
    (_bad("captions", [{"text": "a # b", "start": 0.0, "end": 0.0}]), "contains '#'"),
    (_bad("captions", [{"text": "two\nlines", "start": 0.0, "end": 0.0}]), "line break"),
    (_bad("captions", [{"text": "x y", "start": 2.0, "end": 1.0}]), "0 <= start <= end"),
    (_bad("captions", [{"text": "x y", "start": float("nan"), "end": 0.0}]), "finite"),
    (_bad("captions", [{"text": "   ", "start": 0.0, "end": 0.0}]), "non-empty"),
    (_bad("captions", [{"text": "1 2 3", "start": 0.0, "end": 0.0}]), "no word/POS token"),
    (_bad("tokens", [["a/DET"]]), "1 token lists for 2 captions"),
    (_bad("tokens", [["walk"], None]), "not word/POS"),
    (_bad("tokens", [["a/b/c"], None]), "not word/POS"),
    (_bad("tokens", [[], None]), "no word/POS token"),
    (_edit_splits(test=["000001", "M000001", "000099"]), "without a clip"),
    (_edit_splits(test=["000001", "M000001", "000003"]), "listed in train and again in test"),
    (_edit_splits(val=["000002", "M000002", "M000001"], test=["000001"]), "mirror M000001 is in val"),
    (_edit_splits(val="000002"), "got a str"),
    (_edit_splits(extra=[]), "exactly the keys"),
])
def test_writer_rejects_bad_input(tmp_path, edit, message):
    clips, splits = _dataset()
    edit(clips, splits)
    with pytest.raises(HML3DExportError, match=message):
        write_hml3d(tmp_path / "out", clips, np.zeros(263), np.ones(263), splits)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("mean, std, message", [
    (np.zeros(262), np.ones(263), r"mean: shape \(262,\)"),
    (np.zeros(263), np.r_[np.ones(262), 0.0], "std: 1 dimension"),
    (np.zeros(263), np.r_[np.ones(262), np.nan], "std: 1 NaN"),
])
def test_writer_rejects_bad_stats(tmp_path, mean, std, message):
    clips, splits = _dataset()
    with pytest.raises(HML3DExportError, match=message):
        write_hml3d(tmp_path / "out", clips, mean, std, splits)
    assert os.listdir(tmp_path) == []


def test_clip_in_no_split_is_written_unlisted(tmp_path):
    clips, splits = _dataset()
    splits["test"] = ["000001"]  # M000001 in no split, as the release leaves 007975 / M007975 out
    summary = write_hml3d(tmp_path / "o", clips, np.zeros(263), np.ones(263), splits)
    assert summary["unlisted"] == 1 and summary["splits"]["all"] == 7
    assert "M000001" not in (tmp_path / "o" / "all.txt").read_text()
    assert _only(tmp_path / "o") == [("new_joint_vecs/M000001.npy", "unlisted"),
                                     ("new_joints/M000001.npy", "unlisted"), ("texts/M000001.txt", "unlisted")]


def test_objects_with_attributes_and_no_tokens_field(tmp_path):
    class Clip:
        def __init__(self, d):
            self.id, self.features, self.joints, self.captions = d["id"], d["features"], d["joints"], d["captions"]

    clip = Clip(_clip("000000", 50, 1))
    write_hml3d(tmp_path / "o", [clip], np.zeros(263), np.ones(263), {"train": ["000000"], "val": [], "test": []})
    assert validate_hml3d(tmp_path / "o") == []


# --- tagger ------------------------------------------------------------------------------------

def test_readme_example_tokens():
    assert tokenize_caption(README_CAPTION, backend="fallback") == README_TOKENS


@pytest.mark.parametrize("caption, tokens", [
    ("A Person's feet are jumping up and down 3 times.",
     "a/DET person/NOUN foot/NOUN are/AUX jump/VERB up/ADP and/CCONJ down/ADP time/NOUN"),
    ("a man does a counter-clockwise spin", "a/DET man/NOUN does/AUX a/DET counterclockwise/ADJ spin/NOUN"),
    ("he spins counter-clockwise", "he/PRON spin/VERB counterclockwise/ADV"),
    ("the figure stepped to the left, then rotated and tumbled",
     "the/DET figure/NOUN step/VERB to/ADP the/DET left/NOUN then/ADV rotate/VERB and/CCONJ tumble/VERB"),
    ("someone begins to run and carries boxes",
     "someone/PRON begin/VERB to/PART run/VERB and/CCONJ carry/VERB box/NOUN"),
    ("he turns right and lunges with his right leg",
     "he/PRON turn/VERB right/ADV and/CCONJ lunge/VERB with/ADP his/DET right/ADJ leg/NOUN"),
    ("she slowly raises both arms", "she/PRON slowly/ADV raise/VERB both/DET arm/NOUN"),
    ("turns to the left and kicks with the left foot",
     "turn/VERB to/ADP the/DET left/NOUN and/CCONJ kick/VERB with/ADP the/DET left/ADJ foot/NOUN"),
    ("a person walks back", "a/DET person/NOUN walk/VERB back/ADV"),
    ("", ""),
])
def test_fallback_rules(caption, tokens):
    assert tokenize_caption(caption, backend="fallback") == tokens.split()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=120))
def test_tokens_are_word_pos_and_deterministic(text):
    tokens = tokenize_caption(text, backend="fallback")
    assert tokens == tokenize_caption(text, backend="fallback")
    for token in tokens:
        word, pos = token.split("/")
        assert word.isalpha() and word == word.lower() and pos.isalpha() and pos.isupper()
        assert TOKEN_RE.fullmatch(token)


def test_backend_choice():
    with pytest.raises(ValueError, match="backend"):
        tokenize_caption("a man walks", backend="nltk")
    with pytest.raises(TypeError):
        tokenize_caption(b"a man walks")  # type: ignore[arg-type]
    if not SPACY_INSTALLED:
        assert tagger_name() == "fallback-1"
        assert tokenize_caption(README_CAPTION) == README_TOKENS
        with pytest.raises(RuntimeError, match="not installed"):
            tokenize_caption("a man walks", backend="spacy")


def test_spacy_backend_follows_text_process():
    if not SPACY_INSTALLED:
        pytest.skip("the optional packages spacy and en_core_web_sm are not installed")
    assert _spacy_nlp() is not None
    tokens = tokenize_caption(README_CAPTION, backend="spacy")
    # POS of "his" depends on the spaCy version (DET in the release); the words must match.
    assert [t.split("/")[0] for t in tokens] == [t.split("/")[0] for t in README_TOKENS]
    assert tagger_name("spacy").startswith("spacy-")
    assert all(TOKEN_RE.fullmatch(t) for t in tokenize_caption("A T-pose, then 2 jumps!", backend="spacy"))
