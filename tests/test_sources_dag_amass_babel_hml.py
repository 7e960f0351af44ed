"""The sources DAG over synthetic AMASS, BABEL, HumanML3D and Human3.6M: clip counts, skipped
shape files, refused paths quarantined one by one, incrementality, and outputs equal to the readers'."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import motionpipe

SOURCES = {"humanact12": "raw/humanact12", "amass": "raw/amass", "babel": "raw/babel/babel_v1.0_release",
           "babel_labels": "raw/babel", "hml_index": "raw/humanml3d", "hml_texts": "raw/humanml3d",
           "hml_splits_files": "raw/humanml3d", "h36m_expmap": "raw/h36m/dataset", "h36m_d3": "raw/h36m",
           "h36m_videopose3d": "raw/h36m"}


mp = motionpipe


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    mp("synth", "--out", str(root), "--sources", "amass", "babel", "humanml3d", "h36m", "--clips", "8", "--seed", "5")
    return root


def make_workspace(raw: Path, where: Path) -> Path:
    shutil.copytree(raw, where / "raw")
    toml = ["[run]", 'dag = "sources"', "[executor]", 'kind = "serial"']
    for name, path in SOURCES.items():
        toml += [f"[sources.{name}]", f'path = "{path}"']
    # The DAG's other sources (NTU, HumanAct12, UESTC) are left out: their stages have nothing to do.
    (where / "pipeline.toml").write_text("\n".join(toml) + "\n")
    return where


def status(ws: Path) -> dict[str, dict]:
    return {s["stage"]: s for s in json.loads(mp("-C", str(ws), "status", "--json").stdout)["stages"]}


def output(ws: Path, stage: str, clip: str):
    """A stage's current output for one clip, decoded."""
    from pipeline.cas import BlobStore
    from pipeline.codec import decode
    from pipeline.manifest import Manifest

    manifest = Manifest(ws / ".motionpipe" / "manifest.sqlite", readonly=True)
    digest = manifest.outputs(stage)[clip]
    return decode(BlobStore(ws / ".motionpipe").get(digest))


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    ws = make_workspace(raw, tmp_path_factory.mktemp("ws"))
    return ws, mp("-C", str(ws), "run")


def test_every_source_builds_and_shape_files_are_skipped_with_a_notice(built, raw):
    ws, run = built
    motion_files = sorted(p for p in (raw / "amass").rglob("*.npz") if p.name != "shape.npz")
    shapes = sorted((raw / "amass").rglob("shape.npz"))
    assert shapes and (run.stdout + run.stderr).count("subject shape file, no poses") == len(shapes)
    st = status(ws)
    assert st["amass_clips"]["ok"] == len(motion_files) + len(shapes)
    assert st["amass_clips"]["outputs"] == len(motion_files)
    index_rows = (raw / "humanml3d" / "index.csv").read_text().strip().splitlines()[1:]
    assert st["hml_crops"]["outputs"] == len(index_rows)
    assert st["humanml3d_joints"]["outputs"] == 2 * len(index_rows) and st["humanml3d_joints"]["quarantined"] == 0
    assert st["babel_segments"]["outputs"] > 0 and st["babel_annotations"]["outputs"] > 0
    assert st["h36m_d3_clip"]["outputs"] == st["h36m_expmap_clip"]["outputs"] == st["h36m17"]["outputs"]
    assert "no-op" in mp("-C", str(ws), "run").stdout


def test_humanml3d_clip_equals_the_readers_applied_by_hand(built, raw):
    from schemas.clip import ClipRecord
    from stages.readers.amass import read_amass_npz
    from stages.readers.humanml3d import amass_pose_data, crop_index_row, mirror_joints, parse_index_csv

    ws, _ = built
    rows = parse_index_csv((raw / "humanml3d" / "index.csv").read_bytes(), "index.csv")
    row = next(r for r in rows if r.source == "amass")
    amass = read_amass_npz(raw / "amass" / f"{row.source_clip_id}.npz", rel=f"{row.source_clip_id}.npz")
    expected = crop_index_row(amass_pose_data(amass.joints[0].astype(np.float64),
                                              amass.source_meta["mocap_framerate_raw"]), row)
    clip = ClipRecord.from_record(output(ws, "humanml3d_joints", row.new_name))
    np.testing.assert_allclose(clip.joints[0], expected, atol=1e-6)
    assert clip.frame == "humanml3d" and clip.source_meta["split"] in ("train", "val", "test")
    assert clip.captions and clip.captions[0]["text"]
    mirrored = ClipRecord.from_record(output(ws, "humanml3d_joints", "M" + row.new_name))
    np.testing.assert_allclose(mirrored.joints[0], mirror_joints(expected), atol=1e-6)


def test_babel_segments_carry_the_action_label_and_the_raw_label_caption(built):
    ws, _ = built
    from schemas.clip import ClipRecord
    from pipeline.manifest import Manifest

    manifest = Manifest(ws / ".motionpipe" / "manifest.sqlite", readonly=True)
    clip_id = sorted(manifest.outputs("babel_segments"))[0]
    seg = ClipRecord.from_record(output(ws, "babel_segments", clip_id))
    parent = ClipRecord.from_record(output(ws, "amass_clips", clip_id.split("#")[0]))
    annotation = output(ws, "babel_annotations", clip_id.split("#")[0])
    assert clip_id.split("#")[1] in {s["seg_id"] for s in annotation["segments"]}
    assert seg.labels[0]["space"] == "babel120" and seg.captions[0]["text"]
    assert 0 < seg.frames <= parent.frames
    lo, hi = seg.provenance["frame_range"]
    np.testing.assert_array_equal(seg.joints, parent.joints[:, lo:hi])


def test_paths_that_escape_the_root_are_quarantined_alone_and_never_opened(raw, tmp_path):
    ws = make_workspace(raw, tmp_path)
    secret = tmp_path / "secret.npz"
    secret.write_bytes(b"must never be read")
    release = ws / "raw" / "babel" / "babel_v1.0_release" / "val.json"
    data = json.loads(release.read_text())
    sid = sorted(data, key=int)[0]
    data[sid]["feat_p"] = "CMU/CMU/../../../../secret.npz"
    release.write_text(json.dumps(data, indent=2))
    index = ws / "raw" / "humanml3d" / "index.csv"
    lines = index.read_text().splitlines()
    name = lines[1].rsplit(",", 1)[1]
    lines[1] = f"./pose_data/../../secret.npy,0,10,{name}"
    index.write_text("\n".join(lines) + "\n")
    (ws / "raw" / "amass" / "CMU" / "zz").mkdir(parents=True)
    os.symlink(secret, ws / "raw" / "amass" / "CMU" / "zz" / "evil_poses.npz")  # a symlink out of the root
    run = mp("-C", str(ws), "run", check=False)
    assert run.returncode == 1
    rows = json.loads(mp("-C", str(ws), "quarantine", "list", "--json").stdout)
    assert sorted((r["stage"], r["clip"]) for r in rows) == [("amass_clips", "CMU/zz/evil_poses"),
                                                            ("babel_sequence", f"val/{sid}"),
                                                            ("hml_row", name[:-4])]
    assert all("PathEscapeError" == r["error_type"] and "refused" in r["message"] for r in rows)
    st = status(ws)
    assert st["humanml3d_joints"]["outputs"] == 2 * (len(lines) - 2)  # every other row still built


def test_changing_one_amass_file_reruns_only_its_clips(raw, tmp_path):
    from stages.readers.humanml3d import parse_index_csv

    ws = make_workspace(raw, tmp_path)
    mp("-C", str(ws), "run")
    rows = parse_index_csv((ws / "raw" / "humanml3d" / "index.csv").read_bytes(), "index.csv")
    target = next(r for r in rows if r.source == "amass").source_clip_id
    path = ws / "raw" / "amass" / f"{target}.npz"
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["trans"] = arrays["trans"] + 0.25
    np.savez(path, **arrays)
    done = mp("-C", str(ws), "run")
    run = done.stdout + done.stderr
    assert "[amass_clips] done: 1 executed" in run
    assert "[hml_pose_data] done: 1 executed" in run
    n_rows = sum(r.source_clip_id == target for r in rows)
    assert f"[humanml3d_joints] done: {2 * n_rows} executed" in run
    untouched = [line for line in run.splitlines() if line.startswith(("[h36m", "[babel_label_index]", "[hml_row]"))
                 and "done:" in line]
    assert untouched and all("executed" not in line for line in untouched)


def test_body_models_drive_amass_joints_and_humanml3d_picks_its_own_gender(raw, tmp_path):
    """With SMPL+H models configured, AMASS joints come from the file's gender model; HumanML3D's
    pose data use the male model only for a str "male" (a bytes b"male" gets the female model)."""
    from synthetic_body_model import write_synthetic_model

    from schemas.clip import ClipRecord
    from stages.body.models import BodyModelConfig, joints_from_pose, load_body_model
    from stages.readers.amass import read_amass_npz
    from stages.readers.humanml3d import amass_pose_data

    ws = make_workspace(raw, tmp_path)
    models = {g: write_synthetic_model(ws / "models" / "smplh", "smplh", g, layout="amass", seed=i)
              for i, g in enumerate(("male", "female"))}
    with open(ws / "pipeline.toml", "a") as f:
        f.write('[sources.body_models]\npath = "models"\n')
    mp("-C", str(ws), "run")
    loaded = {g: load_body_model(BodyModelConfig("smplh", m.path, g, 10)) for g, m in models.items()}
    clips = {}
    for path in sorted((ws / "raw" / "amass").rglob("*_poses.npz")):
        rel = path.relative_to(ws / "raw" / "amass").as_posix()
        clips[rel[:-4]] = read_amass_npz(path, rel=rel)
    by_encoding = {(c.source_meta["gender"], c.source_meta["gender_encoding"]): cid for cid, c in clips.items()}
    assert ("male", "bytes") in by_encoding and ("male", "str") in by_encoding
    for (gender, encoding), cid in sorted(by_encoding.items()):
        if gender not in loaded:
            continue
        plain = clips[cid]
        expected = read_amass_npz(ws / "raw" / "amass" / f"{cid}.npz", rel=f"{cid}.npz", body_model=loaded[gender])
        got = ClipRecord.from_record(output(ws, "amass_clips", cid))
        np.testing.assert_allclose(got.joints, expected.joints, atol=1e-5)
        hml_gender = "male" if (gender, encoding) == ("male", "str") else "female"
        aa = plain.channels["axis_angle"][0].reshape(plain.frames, 156)
        joints = joints_from_pose(loaded[hml_gender], aa[:, :3], aa[:, 3:66], betas=plain.source_meta["betas"][:10],
                                  transl=plain.root[0], left_hand_pose=aa[:, 66:111], right_hand_pose=aa[:, 111:])
        pose = ClipRecord.from_record(output(ws, "hml_pose_data", cid))
        np.testing.assert_allclose(pose.joints[0], amass_pose_data(joints.astype(np.float64),
                                                                   plain.source_meta["mocap_framerate_raw"]),
                                   atol=1e-5, err_msg=f"{cid} ({gender}, {encoding})")
        assert any(f"SMPL+H {hml_gender} model" in n for n in pose.provenance["notes"])
