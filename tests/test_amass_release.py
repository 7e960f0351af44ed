"""Release-shaped synthetic AMASS + BABEL + HumanML3D (`synth_amass_release`): the featp_2_fps.json
counts and rate mix, files the project's readers accept, determinism, distinct content, HumanML3D
rows near the release's share and sub-range captions."""

from __future__ import annotations

import collections
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from stages.readers import humanml3d as hm
from stages.readers.amass import NoMotionData, normalise_fps, read_amass_npz
from stages.readers.babel import amass_rel_path, load_babel_json, load_featp_fps, load_label_index, segment_table
from stages.synth import amass_release as ar
from stages.synth import motion as mo
from stages.synth.release_scale import release_count
from stages.synth.humanact12_release import synth_humanact12_release
from stages.synth.humanml3d_writer import synth_humanml3d

SCALE = 0.004


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("release")
    synth_humanact12_release(root, 0.02, 0)
    names = sorted(p.name for p in (root / "humanact12").glob("*.npy"))
    info = ar.synth_amass_release(root, SCALE, seed=0, humanact12_names=names)
    return root, info, names


def _motion_files(root: Path) -> dict[str, Path]:
    folder = root / "amass"
    return {p.relative_to(folder).as_posix(): p for p in folder.rglob("*_poses.npz")}


def test_plan_has_the_featp_2_fps_counts_and_the_path_quirk_folders():
    plan = ar.release_plan()
    assert len(plan) == len({f.rel for f in plan}) == ar.RELEASE_FILES == 12_660
    assert collections.Counter(f.fps for f in plan) == ar.RELEASE_RATES
    assert sum(ar.RELEASE_RATES.values()) == 12_660
    folders = collections.Counter(f.dataset for f in plan)
    assert set(folders) >= set(hm.LEAD_IN_TRIM_SECONDS) | {"BioMotionLab_NTroje", "KIT", "CMU", "BMLmovi", "SSM_synced"}
    babel = {"BioMotionLab_NTroje": 1118, "KIT": 1438, "CMU": 764, "BMLmovi": 611, "Eyes_Japan_Dataset": 295}
    for folder, count in babel.items():  # BABEL's feat_p counts over 4,720 sequences, scaled
        assert abs(folders[folder] - count * 12_660 / 4_720) <= 1, folder
    assert {f.fps for f in plan if f.dataset == "KIT"} == {100.0}
    assert {f.gender_as_bytes for f in plan} == {True, False}
    assert {f.framerate_key for f in plan} == {None, "mocap_frame_rate"}
    assert {f.action for f in plan} == set(mo.SINGLE_ACTIONS)
    assert any(" " in f.rel for f in plan)  # ACCAD and Eyes_Japan names have spaces, as the real ones


@pytest.mark.parametrize("scale", [0.002, 0.1, 0.5, 1.0])
def test_chosen_files_are_release_count_with_each_rate_keeping_its_share(scale):
    chosen = ar.chosen_files(scale, 7)
    assert len(chosen) == len({f.index for f in chosen}) == release_count(scale, 12_660)
    rates = collections.Counter(f.fps for f in chosen)
    for fps, count in ar.RELEASE_RATES.items():
        expected = scale * count
        assert abs(rates[fps] - expected) <= 4 * math.sqrt(expected * (1 - scale)) + 1, (fps, rates[fps], expected)
    assert ar.chosen_files(scale, 7) == chosen and (scale == 1.0 or ar.chosen_files(scale, 8) != chosen)


@pytest.mark.parametrize("scale", [0.0, -0.1, 1.5])
def test_scale_outside_0_1_is_refused(tmp_path, scale):
    with pytest.raises(ValueError, match="--scale must be in"):
        ar.synth_amass_release(tmp_path, scale)
    assert not (tmp_path / "amass").exists()


def test_amass_files_read_back_with_the_planned_rates_encodings_and_durations(written):
    root, info, _ = written
    files = _motion_files(root)
    planned = {f.rel: f for f in ar.chosen_files(SCALE, 0)}
    assert info["files"] == len(files) == release_count(SCALE, 12_660) == 51 and set(files) == set(planned)
    seconds = []
    for rel, path in sorted(files.items()):
        record = read_amass_npz(path, rel=rel)
        meta, want = record.source_meta, planned[rel]
        frames = record.joints.shape[1]
        assert meta["model_type"] == "smplh" and meta["has_dmpls"] and meta["num_betas"] == 16
        assert meta["mocap_framerate_raw"] == want.fps and record.fps == normalise_fps(want.fps)
        assert meta["framerate_key"] == (want.framerate_key or "mocap_framerate")
        assert meta["gender_encoding"] == ("bytes" if want.gender_as_bytes else "str"), meta["gender_encoding"]
        assert meta["dataset"] == want.dataset and meta["subject"] == want.subject
        assert ar.DURATION_RANGE[0] <= frames / want.fps <= ar.DURATION_RANGE[1] + 1 / want.fps
        assert np.isfinite(record.joints).all() and record.channels["dmpls"].shape == (1, frames, 8)
        seconds.append(frames / want.fps)
    assert 6.0 < np.mean(seconds) < 20.0  # log-normal, mean about 11.8 s over the release
    subjects = {(f.dataset, f.subject) for f in planned.values()}
    shapes = sorted((root / "amass").rglob("shape.npz"))
    assert info["shape_files"] == len(shapes) == len(subjects)
    with pytest.raises(NoMotionData):
        read_amass_npz(shapes[0], rel=shapes[0].relative_to(root / "amass").as_posix())


def test_rare_planned_files_write_the_quirky_keys(tmp_path):
    plan = ar.release_plan()
    ssm = next(f for f in plan if f.framerate_key == "mocap_frame_rate")
    eyes = next(f for f in plan if f.fps == 250.0)
    for planned in (ssm, eyes):
        clip = ar.write_planned_file(tmp_path, planned, seed=1)
        record = read_amass_npz(tmp_path / planned.rel, rel=planned.rel)
        assert record.source_meta["mocap_framerate_raw"] == planned.fps and clip["frames"] == record.joints.shape[1]
    assert read_amass_npz(tmp_path / ssm.rel, rel=ssm.rel).source_meta["framerate_key"] == "mocap_frame_rate"
    assert eyes.dataset == "Eyes_Japan_Dataset"


def test_every_motion_file_has_distinct_content(written):
    root, _, _ = written
    files = _motion_files(root)
    digests = {hashlib.sha256(p.read_bytes()).hexdigest() for p in files.values()}
    assert len(digests) == len(files)
    first = [np.load(p)["poses"][:30] for p in list(files.values())[:12]]
    for i in range(len(first)):
        for j in range(i + 1, len(first)):
            assert not np.allclose(first[i], first[j], atol=1e-3)


def test_babel_covers_every_written_file_and_reads_back(written):
    root, info, _ = written
    files = _motion_files(root)
    release = root / "babel" / "babel_v1.0_release"
    sequences = {}
    for name in ("train", "val", "test", "extra_train", "extra_val"):
        for seq in load_babel_json((release / f"{name}.json").read_bytes(), f"{name}.json"):
            sequences.setdefault(name, []).append(seq)
    dense = [s for name in ("train", "val", "test") for s in sequences[name]]
    assert len(dense) == info["babel_sequences"] == len(files)
    fps = load_featp_fps((root / "babel" / "featp_2_fps.json").read_bytes(), "featp_2_fps.json")
    planned = {f.rel: f for f in ar.chosen_files(SCALE, 0)}
    assert {amass_rel_path(feat_p) for feat_p in fps} == set(files)
    assert all(fps[feat_p] == planned[amass_rel_path(feat_p)].fps for feat_p in fps)
    assert "walk" in load_label_index((root / "babel" / "action_label_2_idx.json").read_bytes(), "labels")
    for seq in dense + sequences["extra_train"]:
        rel = amass_rel_path(seq.feat_p)
        frames = np.load(files[rel])["poses"].shape[0]
        assert abs(seq.dur - frames / fps[seq.feat_p]) < 0.01
        rows = segment_table(seq, fps[seq.feat_p], frames)
        assert rows and all(0 <= r["start_frame"] <= r["end_frame"] <= frames for r in rows)


def test_humanml3d_index_references_written_files_with_about_the_release_share_of_rows(written):
    root, info, names = written
    files = _motion_files(root)
    base = root / "humanml3d"
    rows = hm.parse_index_csv((base / "index.csv").read_bytes(), "index.csv")
    assert [r.error for r in rows if r.error] == []
    amass = [r for r in rows if r.source == hm.SOURCE_AMASS]
    humanact12 = [r for r in rows if r.source == hm.SOURCE_HUMANACT12]
    assert len(rows) == info["hml_rows"] and len(amass) == info["hml_amass_rows"]
    assert sorted(r.source_clip_id + ".npy" for r in humanact12) == names and len(names) == 24
    target = SCALE * ar.HUMANML3D_AMASS_ROWS  # 53.7
    assert abs(len(amass) - target) <= 8, (len(amass), target)
    planned = {f.rel: f for f in ar.chosen_files(SCALE, 0)}
    for row in amass:
        rel = row.source_clip_id + ".npz"
        assert rel in files
        frames = np.load(files[rel])["poses"].shape[0]
        trimmed = len(range(0, frames, hm.downsample_step(planned[rel].fps))) - hm.lead_in_frames(row.dataset)
        assert 0 <= row.start_frame and row.start_frame + hm.TARGET_FPS * 2 < row.end_frame <= trimmed
    assert {r.dataset for r in amass} <= {f.dataset for f in planned.values()}


def test_humanml3d_texts_carry_sub_range_captions_and_splits_cover_every_id(written):
    root, info, _ = written
    base = root / "humanml3d"
    rows = hm.parse_index_csv((base / "index.csv").read_bytes(), "index.csv")
    texts = sorted((base / "texts").glob("*.txt"))
    assert len(texts) == info["texts"] == 2 * len(rows)
    windowed = whole = 0
    for row in rows:
        lines = hm.parse_text_file((base / "texts" / f"{row.new_name}.txt").read_bytes(), row.new_name)
        mirrored = hm.parse_text_file((base / "texts" / f"M{row.new_name}.txt").read_bytes(), row.new_name)
        assert lines and [(x.start, x.end) for x in lines] == [(x.start, x.end) for x in mirrored]
        for line in lines:
            if (line.start, line.end) == (0.0, 0.0):
                whole += 1
                continue
            windowed += 1
            assert row.source == hm.SOURCE_AMASS and line.end - line.start >= 2.5 - 0.1
            assert line.end * hm.TARGET_FPS <= row.end_frame - row.start_frame
    assert windowed >= 3 and whole > windowed
    all_ids = hm.parse_split_file((base / "all.txt").read_bytes(), "all.txt")
    assert len(all_ids) == 2 * len(rows)
    parts = [hm.parse_split_file((base / f"{s}.txt").read_bytes(), s) for s in ("train", "val", "test")]
    assert sorted(sum(parts, [])) == sorted(all_ids)


def test_same_scale_and_seed_give_identical_bytes_another_seed_others(tmp_path):
    a = ar.synth_amass_release(tmp_path / "a", 0.002, seed=3, humanact12_names=[])
    b = ar.synth_amass_release(tmp_path / "b", 0.002, seed=3)
    c = ar.synth_amass_release(tmp_path / "c", 0.002, seed=4)
    assert a == {**b, "folder": a["folder"]} and a["files"] == 25
    da, db, dc = (_digests(tmp_path / k) for k in "abc")
    assert da == db and len(da) == a["files"] + a["shape_files"] + 7 + 1 + a["texts"] + 5
    assert sum((tmp_path / "a" / rel).stat().st_size for rel in da) == a["bytes"]
    motion = {digest for rel, digest in da.items() if rel.startswith("amass/")}
    assert len(motion) == a["files"] + a["shape_files"] and not motion & set(dc.values())


def test_long_window_any_length_and_rate_distinct_continuous_and_bounded():
    rng = np.random.default_rng(0)
    a = mo.long_window("walk", 15_000, 250.0, rng)  # 60 s at 250 fps
    b = mo.long_window("walk", 15_000, 250.0, rng)
    assert a.joints.shape == (1, 15_000, 24, 3) and a.axis_angle.shape == (1, 15_000, 24, 3) and a.fps == 250.0
    assert not np.allclose(a.joints, b.joints, atol=1e-2)
    np.testing.assert_allclose(a.root[:, 0, [0, 2]], 0.0)
    assert 50 < a.root[0, -1, 2] < 90  # walking forward for 60 s at about 1.1 m/s
    c = mo.long_window("sit", 1200, 120.0, rng)
    step = np.linalg.norm(np.diff(c.joints[0].astype(np.float64), axis=0), axis=-1)
    assert step.max() < 0.05  # resampled smoothly: no jumps between frames at 120 fps
    with pytest.raises(ValueError, match="longer than"):
        mo.long_window("walk", 100 * 120, 120.0, rng)
    with pytest.raises(ValueError, match="single-person"):
        mo.long_window("approach_handshake", 10, 20.0, rng)


def test_synth_humanml3d_amass_rows_aims_at_the_asked_count(tmp_path):
    clips = [{"rel": f"CMU/{i:02d}/{i:02d}_01_poses.npz", "fps": 120.0, "frames": 1200, "dataset": "CMU",
              "action": "walk"} for i in range(100)]
    short = [{"rel": "CMU/99/99_01_poses.npz", "fps": 120.0, "frames": 200, "dataset": "CMU", "action": "walk"}]
    many = synth_humanml3d(tmp_path / "a", clips + short, [], 0, amass_rows=150)
    assert abs(many["amass_rows"] - 150) <= 20 and many["skipped"] == ["CMU/99/99_01_poses.npz"]
    few = synth_humanml3d(tmp_path / "b", clips, [], 0, amass_rows=40)
    assert few["amass_rows"] == 100  # at least one crop per usable clip
    capped = synth_humanml3d(tmp_path / "c", clips, [], 0, amass_rows=10_000)
    assert capped["amass_rows"] == 300  # at most three
