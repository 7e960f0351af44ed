"""Release-shaped synthetic HumanAct12 and UESTC (`motionpipe synth --scale F`): the releases'
class shares and name sets, read back by the project's own readers; motion-bank windows."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from conftest import motionpipe as mp

from stages.readers.humanact12 import HumanAct12Poses, parse_name, read_raw_file
from stages.readers.uestc import DroppedClipError, UESTCReader
from stages.readers.uestc import parse_name as uestc_name
from stages.synth import humanact12_release as ha12
from stages.synth import motion as mo
from stages.synth import uestc_release as uestc


def test_humanact12_at_full_scale_has_the_release_fine_class_counts():
    actions = ha12.chosen_actions(1.0, 0)
    assert len(actions) == 1191 and collections.Counter(actions) == ha12.FINE_COUNTS
    assert len(ha12.chosen_actions(0.1, 3)) == 119


def test_uestc_release_cells_have_the_release_marginals():
    cells = uestc.release_cells()
    assert len(cells) == len(set(cells)) == 25_600
    assert {a for a, _, _, _ in cells} == set(range(40)) and {s for _, _, s, _ in cells} == set(range(1, 119))
    assert set(collections.Counter(v for _, v, _, _ in cells).values()) == {3200}
    assert set(collections.Counter(c for _, _, _, c in cells).values()) == {12_800}


def test_synth_scale_humanact12_and_uestc_read_back(tmp_path):
    out = mp("synth", "--out", str(tmp_path), "--scale", "0.02", "--sources", "humanact12", "uestc").stdout
    assert "humanact12: " in out and "uestc: " in out and "MB/s" in out
    files = sorted((tmp_path / "humanact12").glob("*.npy"))
    assert len(files) == round(0.02 * 1191)
    poses = HumanAct12Poses(tmp_path / "HumanAct12Poses" / "humanact12poses.pkl")
    assert len(poses) == len(files)
    for f in files:
        fields, record = parse_name(f.name), read_raw_file(f)
        frames = record.joints.shape[1]  # (persons, frames, joints, 3)
        assert 20 <= frames <= 300 and fields["end_frame"] - fields["start_frame"] + 1 >= frames
    reader = UESTCReader(tmp_path / "uestc")
    assert len(reader) == round(0.02 * 25_600) and reader.names == sorted(reader.names)
    read = dropped = 0
    for i in range(len(reader)):
        uestc_name(reader.names[i])
        try:
            clip = reader.read(i)
        except DroppedClipError:
            dropped += 1
            continue
        assert 40 <= clip.joints.shape[1] <= 300 and np.isfinite(clip.joints).all()
        read += 1
    assert read > 0 and read + dropped == len(reader)


def test_bank_windows_are_distinct_and_start_at_the_origin():
    rng = np.random.default_rng(0)
    a, b = mo.bank_window("walk", 80, 20.0, rng), mo.bank_window("walk", 80, 20.0, rng)
    assert a.joints.shape == (1, 80, 24, 3) and a.axis_angle.shape == (1, 80, 24, 3) and a.root.shape == (1, 80, 3)
    assert not np.array_equal(a.joints, b.joints)
    np.testing.assert_allclose(a.root[:, 0, [0, 2]], 0.0)
    with pytest.raises(ValueError, match="frames must be 1..300"):
        mo.bank_window("walk", 301, 20.0, rng)


def test_synth_scale_h36m_writes_release_length_takes_the_reader_parses(tmp_path):
    from stages.readers.h36m import parse_expmap_text
    from stages.synth.h36m_writer import RELEASE_FRAMES, RELEASE_TAKES

    out = mp("synth", "--out", str(tmp_path), "--scale", "0.02", "--sources", "h36m").stdout
    assert "h36m: " in out and "MB/s" in out
    takes = sorted((tmp_path / "h36m" / "dataset").glob("S*/*.txt"))
    assert len(takes) == round(0.02 * RELEASE_TAKES)
    assert len(list((tmp_path / "h36m").glob("S*/MyPoseFeatures/D3_Positions/*.cdf"))) == len(takes)
    for take in takes:
        rows = parse_expmap_text(take.read_bytes(), take.name)
        assert RELEASE_FRAMES[0] <= rows.shape[0] < RELEASE_FRAMES[1] and rows.shape[1] == 99


def test_synth_scale_amass_family_indexes_the_humanact12_clips_written_with_it(tmp_path):
    from stages.readers import humanml3d as hm

    out = mp("synth", "--out", str(tmp_path), "--scale", "0.002", "--sources", "humanact12", "humanml3d").stdout
    assert "amass + babel + humanml3d: folder=" in out and "files=25," in out  # one writer for the three
    assert (tmp_path / "babel" / "babel_v1.0_release" / "train.json").is_file()
    rows = [r for r in hm.parse_index_csv((tmp_path / "humanml3d" / "index.csv").read_bytes(), "index.csv")]
    humanact12 = sorted(r.source_path.rsplit("/", 1)[1] for r in rows if "humanact12" in r.source_path)
    assert humanact12 == sorted(p.name for p in (tmp_path / "humanact12").glob("*.npy"))
    assert len(humanact12) == round(0.002 * 1191)

