"""The dataset commands (synth, convert, inspect) and the sources DAG on synthetic data."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO


def mp(*args: str, cwd=REPO, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, cwd=cwd)
    if check and out.returncode != 0:
        raise AssertionError(f"motionpipe {' '.join(args)}: {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    mp("synth", "--out", str(root), "--sources", "humanact12", "uestc", "--clips", "8", "--seed", "3")
    return root


def test_synth_is_deterministic(synth, tmp_path):
    mp("synth", "--out", str(tmp_path), "--sources", "humanact12", "uestc", "--clips", "8", "--seed", "3")
    for rel in ("HumanAct12Poses/humanact12poses.pkl", "uestc/vibe_cache_refined.pkl", "uestc/info/names.txt"):
        assert (synth / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel
    assert sorted(p.name for p in (synth / "humanact12").iterdir()) == \
        sorted(p.name for p in (tmp_path / "humanact12").iterdir())


def test_convert_writes_every_frame_and_the_metadata(synth, tmp_path):
    raw = sorted((synth / "humanact12").glob("*.npy"))[0]
    out = tmp_path / "clip.npz"
    mp("convert", "--source", "humanact12", str(raw), "-o", str(out))
    with np.load(out, allow_pickle=False) as z:
        source = np.load(raw, allow_pickle=False)
        assert z["joints"].dtype == np.float32 and z["joints"].shape == (1, *source.shape)
        np.testing.assert_array_equal(z["joints"][0], source.astype(np.float32))
        assert float(z["fps"]) == 20.0 and len(z["joint_names"]) == 24 and z["joint_names"][0] == "pelvis"
        meta = json.loads(str(z["metadata"]))
    assert meta["labels"][0]["space"] == "humanact12_coarse"
    assert meta["provenance"]["path"] == raw.name


def test_convert_pickle_entry_and_inspect(synth, tmp_path):
    pkl = synth / "HumanAct12Poses" / "humanact12poses.pkl"
    missing = mp("convert", "--source", "humanact12-pkl", str(pkl), "-o", str(tmp_path / "x.npz"), check=False)
    assert missing.returncode == 2 and "pass --index N (0..7)" in missing.stderr
    mp("convert", "--source", "humanact12-pkl", str(pkl), "--index", "3", "-o", str(tmp_path / "e.npz"))
    info = json.loads(mp("inspect", str(tmp_path / "e.npz"), "--json").stdout)
    assert info["frames"] > 0 and info["actors"] == 1 and info["rotations"]
    text = mp("inspect", str(synth / "uestc"), "--source", "uestc", "--index", "0").stdout
    assert "uestc" in text and "label uestc" in text
    uestc = json.loads(mp("inspect", str(synth / "uestc"), "--source", "uestc", "--index", "0", "--json").stdout)
    assert uestc["rotations"] and uestc["joints"] == 18  # SMPL-24 rotations beside the 18 joints


def test_bad_input_is_one_clear_line(tmp_path):
    bad = tmp_path / "P01G01R01F0000T0010A0201.npy"
    bad.write_bytes(b"not a numpy file")
    out = mp("convert", "--source", "humanact12", str(bad), "-o", str(tmp_path / "o.npz"), check=False)
    assert out.returncode == 2 and str(bad) in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_sources_dag_quarantines_a_malformed_file_and_keeps_the_rest(synth, tmp_path):
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(synth, ws / "raw")
    (ws / "raw" / "ntu").mkdir()
    bad = ws / "raw" / "humanact12" / "P12G03R04F9000T9010A0201.npy"
    bad.write_bytes(b"\x93NUMPY garbage")
    toml = ["[run]", 'dag = "sources"', "[executor]", 'kind = "serial"']
    for name, path in (("ntu", "raw/ntu"), ("humanact12", "raw/humanact12"), ("humanact12_actor", "raw/HumanAct12Poses"),
                       ("uestc", "raw/uestc"), ("uestc_names", "raw/uestc"), ("uestc_frames", "raw/uestc"),
                       ("uestc_classes", "raw/uestc")):
        toml += [f"[sources.{name}]", f'path = "{path}"']
    (ws / "pipeline.toml").write_text("\n".join(toml) + "\n")
    first = mp("-C", str(ws), "run", check=False)
    assert first.returncode == 1 and "P12G03R04F9000T9010A0201" in first.stdout
    rows = json.loads(mp("-C", str(ws), "quarantine", "list", "--json").stdout)
    assert [(r["stage"], r["clip"]) for r in rows] == [("humanact12_clip", "P12G03R04F9000T9010A0201")]
    assert bad.name in rows[0]["message"]
    status = {s["stage"]: s for s in json.loads(mp("-C", str(ws), "status", "--json").stdout)["stages"]}
    assert status["humanact12_clip"]["outputs"] == 8 and status["uestc_clips"]["outputs"] == 8
    assert status["humanact12_actor_clips"]["outputs"] == 8


def test_mapping_stage_keeps_the_tree_prefix_and_its_rotations():
    from schemas.clip import ClipRecord
    from stages.body.mapping import map_clip

    rng = np.random.default_rng(0)
    rec = ClipRecord("c", "humanact12", 20.0, "smpl24", rng.normal(size=(1, 5, 24, 3)).astype(np.float32),
                     np.ones((1, 5), bool), rotations=np.broadcast_to(np.eye(3, dtype=np.float32), (1, 5, 24, 3, 3)).copy())
    out = map_clip(rec, "t2m22").validate()
    assert out.skeleton == "t2m22" and out.joints.shape == (1, 5, 22, 3) and out.rotations.shape == (1, 5, 22, 3, 3)
    np.testing.assert_array_equal(out.joints, rec.joints[:, :, :22])
    assert "smpl24 -> t2m22" in out.provenance["notes"][-1]
    with pytest.raises(KeyError, match="no joint mapping smpl24->ntu25"):
        map_clip(rec, "ntu25")


def test_clip_record_validation_names_the_field():
    from pipeline.errors import SchemaError
    from schemas.clip import ClipRecord

    good = dict(clip_id="c", source="s", fps=30.0, skeleton="ntu25",
                joints=np.zeros((1, 4, 25, 3), np.float32), valid=np.ones((1, 4), bool))
    ClipRecord(**good).validate()
    with pytest.raises(SchemaError, match=r"clip\.valid: axis 1 \(T\) is 3 but T=4 elsewhere"):
        ClipRecord(**{**good, "valid": np.ones((1, 3), bool)}).validate()
    with pytest.raises(SchemaError, match=r"clip\.joints: expected dtype float32"):
        ClipRecord(**{**good, "joints": np.zeros((1, 4, 25, 3))}).validate()
    with pytest.raises(SchemaError, match=r"clip\.channels\.depth_xy"):
        ClipRecord(**good, channels={"depth_xy": np.zeros((1, 4, 24, 2), np.float32)}).validate()
    with pytest.raises(SchemaError, match=r"clip\.frame: unknown frame 'z-down'"):
        ClipRecord(**{**good, "frame": "z-down"}).validate()
    with pytest.raises(SchemaError, match=r"clip\.labels\[0\]"):
        ClipRecord(**good, labels=[{"id": 1}]).validate()


def test_body_model_from_the_toml_drives_the_actor_joints(synth, tmp_path):
    """With [sources.body_models] set, ACTOR clips' joints come from that SMPL file through smplx;
    without it, from the pickle's joints3D. Replacing the file reruns exactly the consumers."""
    import shutil

    from synthetic_body_model import write_synthetic_model

    from stages.body.models import BodyModelConfig, joints_from_pose, load_body_model
    from stages.readers.humanact12 import HumanAct12Poses

    ws = tmp_path / "ws"
    (ws / "raw").mkdir(parents=True)
    shutil.copytree(synth / "HumanAct12Poses", ws / "raw" / "HumanAct12Poses")
    toml = ["[run]", 'dag = "sources"', "[executor]", 'kind = "serial"',  # HumanAct12's ACTOR pickle only
            "[sources.humanact12_actor]", 'path = "raw/HumanAct12Poses"']
    (ws / "pipeline.toml").write_text("\n".join(toml) + "\n")
    mp("-C", str(ws), "run")

    def actor_joints():
        import sqlite3

        from pipeline.cas import BlobStore
        from pipeline.codec import decode

        with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as db:
            (digest,) = db.execute("SELECT digest FROM outputs WHERE stage='humanact12_actor_clips' "
                                   "AND clip='humanact12poses_0001'").fetchone()
        return decode(BlobStore(ws / ".motionpipe").get(digest))

    pkl = ws / "raw" / "HumanAct12Poses" / "humanact12poses.pkl"
    entry = HumanAct12Poses(pkl).read(1)
    np.testing.assert_array_equal(actor_joints()["joints"], entry.joints)  # joints3D, no model

    models = ws / "raw" / "models"
    write_synthetic_model(models, "smpl", "neutral")
    (ws / "pipeline.toml").write_text((ws / "pipeline.toml").read_text() + '[sources.body_models]\npath = "raw/models"\n')
    mp("-C", str(ws), "run")
    model_file = next(models.iterdir())
    model = load_body_model(BodyModelConfig("smpl", model_file, "neutral", 10))
    aa = entry.channels["axis_angle"][0].reshape(entry.frames, 72)
    expected = joints_from_pose(model, aa[:, :3], aa[:, 3:]).astype(np.float32)
    got = actor_joints()
    np.testing.assert_allclose(got["joints"][0], expected, atol=1e-6)
    assert "SMPL model" in got["meta"]["provenance"]["notes"][-1]
    again = mp("-C", str(ws), "run")
    assert "no-op" in again.stdout


def test_synthetic_ntu_is_deterministic_and_reads_back(tmp_path):
    for name in ("a", "b"):
        out = mp("synth", "--out", str(tmp_path / name), "--sources", "ntu", "--clips", "8", "--seed", "5", "--quirks")
    truncated = out.stdout.split("truncated=")[1].strip()
    files = sorted(p.name for p in (tmp_path / "a" / "ntu").iterdir())
    assert len(files) == 8
    for f in files:
        assert (tmp_path / "a" / "ntu" / f).read_bytes() == (tmp_path / "b" / "ntu" / f).read_bytes(), f
    from stages.readers.ntu import NtuFormatError, read_ntu

    two_person = [f for f in files if f.endswith("A058.skeleton")]
    assert two_person and read_ntu(tmp_path / "a" / "ntu" / two_person[0]).actors == 2
    with pytest.raises(NtuFormatError, match="truncated"):
        read_ntu(tmp_path / "a" / "ntu" / truncated)
    for f in files:
        if f != truncated:
            assert read_ntu(tmp_path / "a" / "ntu" / f).frames >= 60
