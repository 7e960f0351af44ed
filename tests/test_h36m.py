"""Human3.6M exp-map reader: oracle matches, correct FK, parser errors and fuzzing, splits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.geometry.kinematics import bone_lengths
from stages.readers import h36m
from stages.readers.errors import ReaderError
from stages.readers.h36m import (H36MFormatError, correct_fk, local_pose, martinez_fkl,
                                 parse_clip_name, parse_expmap_text, read_h36m_expmap,
                                 revert_root, split_files, subject_split)

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
SAMPLES = SHARED / "samples" / "h36m_expmap"
ORACLE = SHARED / "oracle" / "h36m"
WALK = SAMPLES / "S1" / "walking_1.txt"
PURCHASES = SAMPLES / "S11" / "purchases_1.txt"


def _need(*paths: Path) -> None:
    for p in paths:
        if not p.exists():
            pytest.skip(f"{p} is absent (../shared)")


@pytest.fixture(scope="module")
def walk_rows() -> np.ndarray:
    _need(WALK)
    return parse_expmap_text(WALK.read_bytes(), "S1/walking_1.txt")


@pytest.fixture(scope="module")
def oracle():
    names = ("reverted", "local_fkl", "global_fkl")
    _need(*(ORACLE / f"S1_walking_1_{n}.npy" for n in names))
    return {n: np.load(ORACLE / f"S1_walking_1_{n}.npy") for n in names}


# --- oracles ----------------------------------------------------------------------------------

def test_parse_sample(walk_rows):
    assert walk_rows.shape == (3476, 99) and walk_rows.dtype == np.float64
    assert np.abs(walk_rows[0, :6]).max() < 1e-6  # first increments are zero


def test_reverted_matches_oracle(walk_rows, oracle):
    rev = revert_root(walk_rows)
    ref = oracle["reverted"]
    assert rev.shape == ref.shape
    # translation (mm, up to a few metres): float32 representability; exp maps: 1e-5 rad
    np.testing.assert_allclose(rev[:, :3], ref[:, :3], rtol=0, atol=5e-4)
    np.testing.assert_allclose(rev[:, 3:6], ref[:, 3:6], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(rev[:, 6:], ref[:, 6:])


def test_martinez_local_matches_oracle(walk_rows, oracle):
    rows = walk_rows.astype(np.float32).astype(np.float64)
    rows[:, :6] = 0.0
    out = martinez_fkl(rows).reshape(-1, 32, 3)
    np.testing.assert_allclose(out, oracle["local_fkl"], rtol=0, atol=1e-3)
    assert np.all(out[:, 0] == 0.0)


def test_martinez_global_matches_oracle(walk_rows, oracle):
    out = martinez_fkl(revert_root(walk_rows)).reshape(-1, 32, 3)
    np.testing.assert_allclose(out, oracle["global_fkl"], rtol=0, atol=1e-3)
    # and from the oracle's own reverted rows
    out2 = martinez_fkl(oracle["reverted"]).reshape(-1, 32, 3)
    np.testing.assert_allclose(out2, oracle["global_fkl"], rtol=0, atol=1e-3)


def test_martinez_batched_equals_single_rows(walk_rows):
    rows = revert_root(walk_rows[:20])
    batched = martinez_fkl(rows)
    single = np.stack([martinez_fkl(r) for r in rows])
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-9)
    assert martinez_fkl(rows[0]).shape == (96,)
    assert martinez_fkl(rows.reshape(4, 5, 99)).shape == (4, 5, 96)


# --- correct FK -------------------------------------------------------------------------------

def test_correct_fk_bone_lengths_constant(walk_rows):
    joints, rot, root, local = correct_fk(walk_rows)
    parents = h36m.PARENTS
    for arr in (joints, local):
        bl = bone_lengths(arr * 1000.0, parents)  # mm
        assert (bl.max(axis=0) - bl.min(axis=0)).max() < 1e-4
        np.testing.assert_allclose(bl, np.broadcast_to(np.linalg.norm(h36m.OFFSETS_MM, axis=1), bl.shape),
                                   rtol=0, atol=1e-4)
    np.testing.assert_allclose(joints[:, 0], root, rtol=0, atol=1e-9)
    np.testing.assert_allclose(local[:, 0], 0.0, atol=0)
    np.testing.assert_allclose(local, local_pose(walk_rows), rtol=0, atol=1e-12)
    # rotations are proper
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)


def test_correct_fk_close_to_reference(walk_rows, oracle):
    """Root-centred, the textbook FK and the reference differ only by the quirk term (README: up
    to about 4.2 mm); root translation equals the reverted channels 0-2."""
    joints, _, root, _ = correct_fk(walk_rows)
    mine = (joints - joints[:, :1]) * 1000.0
    ref = oracle["global_fkl"][..., [0, 2, 1]]  # undo the reference's column swap
    ref = ref - ref[:, :1]
    assert np.abs(mine - ref).max() < 5.0
    np.testing.assert_allclose(root * 1000.0, oracle["reverted"][:, :3], rtol=0, atol=5e-3)


# --- reader -----------------------------------------------------------------------------------

@pytest.mark.parametrize("fk", ["correct", "martinez"])
def test_read_record(fk, oracle):
    _need(WALK)
    rec = read_h36m_expmap(WALK, root=SAMPLES, fk=fk)
    assert rec.skeleton == "h36m32" and rec.fps == 50.0 and rec.frame == "canonical"
    assert rec.joints.shape == (1, 3476, 32, 3) and rec.joints.dtype == np.float32
    assert rec.valid.all()
    assert rec.source_meta["subject"] == "S1" and rec.source_meta["action"] == "walking"
    assert rec.source_meta["subaction"] == 1 and rec.source_meta["split"] == "train"
    assert rec.provenance["path"] == "S1/walking_1.txt"
    assert rec.provenance["digest"].startswith("95dff02e") and rec.provenance["digest"].endswith("66ec")
    assert rec.labels == [{"space": "h36m_action", "id": h36m.ACTIONS.index("walking"), "name": "walking"}]
    np.testing.assert_allclose(rec.root[0] * 1000.0, oracle["reverted"][:, :3], rtol=0, atol=5e-3)
    if fk == "martinez":
        ref = oracle["global_fkl"][..., [0, 2, 1]] / 1000.0
        np.testing.assert_allclose(rec.joints[0], ref, rtol=0, atol=1e-6)
    else:
        assert rec.rotations.shape == (1, 3476, 32, 3, 3) and "local" in rec.channels


def test_read_s11_default_root():
    _need(PURCHASES)
    rec = read_h36m_expmap(PURCHASES)
    assert rec.provenance["path"] == "S11/purchases_1.txt"
    assert rec.source_meta == {"subject": "S11", "action": "purchases", "subaction": 1, "split": "val"}
    assert rec.frames == 1026


def test_read_bad_fk_mode(tmp_path):
    with pytest.raises(ValueError):
        read_h36m_expmap(tmp_path / "S1" / "walking_1.txt", fk="other")


# --- parser errors ----------------------------------------------------------------------------

ROW = ",".join(["0.5"] * 99)


@pytest.mark.parametrize("data, reason", [
    (b"", "empty"),
    (b"\n\n", "empty"),
    ((ROW + "\n" + ",".join(["1"] * 98) + "\n").encode(), "line 2: expected 99"),
    ((ROW + "\n\n" + ROW + "\n").encode(), "line 2: expected 99"),
    ((ROW + "\n" + ROW.replace("0.5", "abc", 1) + "\n").encode(), "line 2: column 0: not a number"),
    ((ROW[:-3] + "nan").encode(), "line 1: column 98: non-finite"),
    (b"\xff" + ROW.encode(), "non-ASCII"),
])
def test_parser_errors(data, reason):
    with pytest.raises(H36MFormatError) as info:
        parse_expmap_text(data, "S9/eating_2.txt")
    msg = str(info.value)
    assert "S9/eating_2.txt" in msg and reason in msg
    assert isinstance(info.value, ReaderError)


def test_parser_accepts_crlf_and_no_final_newline():
    out = parse_expmap_text((ROW + "\r\n" + ROW).encode(), "x")
    assert out.shape == (2, 99) and np.all(out == 0.5)


def test_read_bad_file_names_file(tmp_path):
    p = tmp_path / "S5" / "walking_2.txt"
    p.parent.mkdir()
    p.write_bytes(b"1,2,3\n")
    with pytest.raises(H36MFormatError, match="S5/walking_2.txt: line 1"):
        read_h36m_expmap(p)
    q = tmp_path / "S5" / "notaclip.txt"
    q.write_bytes((ROW + "\n").encode())
    with pytest.raises(H36MFormatError, match="notaclip"):
        read_h36m_expmap(q)


_pieces = st.sampled_from(["0.5", "-1e3", "", " ", ",", "\n", "\r\n", "nan", "inf", "x", "1,2",
                           "\x00", "\xe9", "1e400", "0x10", "1_0", "+.5", ROW, ROW + "\n"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=400),
                 st.lists(_pieces, max_size=12).map(lambda xs: "".join(xs).encode("utf-8"))))
def test_parser_fuzz(data):
    try:
        out = parse_expmap_text(data, "fuzz.txt")
    except H36MFormatError as exc:
        assert "fuzz.txt" in str(exc)
    else:
        assert out.ndim == 2 and out.shape[1] == 99 and out.shape[0] >= 1
        assert np.isfinite(out).all()


# --- names and splits -------------------------------------------------------------------------

def test_splits():
    assert [subject_split(s) for s in ("S1", "S6", "S7", "S8", "S9")] == ["train"] * 5
    assert subject_split("S11") == "val" and subject_split("S5") == "test"
    with pytest.raises(KeyError):
        subject_split("S2")
    groups = split_files(["a/S1/walking_1.txt", "a/S5/eating_2.txt", "a/S11/posing_1.txt",
                          "a/S2/walking_1.txt"])
    assert groups == {"train": ["a/S1/walking_1.txt"], "val": ["a/S11/posing_1.txt"],
                      "test": ["a/S5/eating_2.txt"]}


def test_parse_clip_name():
    assert parse_clip_name("S1/walking_1.txt") == {"subject": "S1", "action": "walking", "subaction": 1}
    assert parse_clip_name("/x/y/S11/takingphoto_2.txt")["action"] == "takingphoto"
    with pytest.raises(H36MFormatError):
        parse_clip_name("S1/Walking 1.txt")


def test_convert_cli_h36m_expmap(tmp_path):
    """``motionpipe convert --source h36m-expmap PATH [--fk martinez] -o OUT.npz`` on the real sample."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    sample = Path(__file__).resolve().parents[2] / "shared" / "samples" / "h36m_expmap" / "S1" / "walking_1.txt"
    if not sample.exists():
        pytest.skip(f"{sample} is absent (../shared)")
    repo = Path(__file__).resolve().parents[1]
    for fk in ("correct", "martinez"):
        out = tmp_path / f"{fk}.npz"
        done = subprocess.run([sys.executable, "-m", "pipeline", "convert", "--source", "h36m-expmap", str(sample),
                               "--fk", fk, "-o", str(out)], capture_output=True, text=True, cwd=repo)
        assert done.returncode == 0, done.stderr
        with np.load(out, allow_pickle=False) as z:
            assert z["joints"].shape[:3] == (1, 3476, 32) and float(z["fps"]) == 50.0
            assert json.loads(str(z["metadata"]))["skeleton"] == "h36m32"
