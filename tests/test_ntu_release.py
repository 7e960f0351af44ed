"""Release-shaped synthetic NTU-120 (`motionpipe synth --scale F --sources ntu`): the release's
names, shares, body counts and missing list, bytes equal to the reference writer's, readable."""

from __future__ import annotations

import collections
import hashlib

import numpy as np
import pytest
from conftest import motionpipe as mp

from stages.readers.ntu import parse_skeleton_bytes
from stages.synth import ntu_release as rel
from stages.synth.ntu_writer import SynthBody, format_number, skeleton_bytes


def test_release_names_are_unique_well_formed_and_every_action_has_its_share():
    names = rel.release_names()
    assert len(names) == len(set(names)) == 114_480
    actions = collections.Counter(int(n[-3:]) for n in names)
    assert set(actions) == set(range(1, 121)) and set(actions.values()) == {954}
    for n in names[:2000]:
        s, c, p, r = int(n[1:4]), int(n[5:8]), int(n[9:12]), int(n[13:16])
        assert 1 <= s <= 32 and 1 <= c <= 3 and 1 <= p <= 106 and 1 <= r <= 2


@pytest.mark.parametrize("k,decimals", [(0, 2), (1, 2), (-1, 2), (10, 2), (99, 2), (100, 2), (101, 2), (123456, 2),
                                        (-250001, 2), (9999999, 2), (1, 4), (-5, 4), (32000, 4), (-99999, 4),
                                        (120000, 4), (932, 4)])
def test_grid_tokens_equal_the_release_number_format(k, decimals):
    assert rel._grid_token(k, decimals) == format_number(k / 10 ** decimals)


def test_fast_text_is_byte_identical_to_the_reference_writer():
    rng = np.random.default_rng(3)
    for name in ("S001C001P001R001A055", "S002C003P010R002A013", "S009C002P050R001A120"):
        xyz = rel.clip_joints(name, rng)
        ids = [rel.BODY_ID + 17 * p for p in range(xyz.shape[1])]
        bodies = [[SynthBody(body_id=ids[p], xyz=xyz[f, p],
                             depth_xy=rel.pixel_grid(rel.project(xyz[f, p], 365.0, 256.0, 212.0)),
                             color_xy=rel.pixel_grid(rel.project(xyz[f, p], 1060.0, 960.0, 540.0)))
                   for p in range(xyz.shape[1])] for f in range(xyz.shape[0])]
        for crlf in (True, False):
            assert rel.skeleton_text(xyz, ids, crlf=crlf) == skeleton_bytes(bodies, crlf=crlf)


def test_mutual_actions_have_two_bodies_and_lengths_follow_the_distribution():
    rng = np.random.default_rng(0)
    assert rel.clip_joints("S001C001P001R001A058", rng).shape[1] == 2
    assert rel.clip_joints("S001C001P001R001A110", rng).shape[1] == 2
    assert rel.clip_joints("S001C001P001R001A042", rng).shape[1] == 1
    lengths = np.array([rel.clip_frames(rng) for _ in range(4000)])
    assert lengths.min() >= 30 and lengths.max() <= 300 and 60 <= np.median(lengths) <= 80


def test_out_of_range_values_are_refused_not_written_wrongly():
    xyz = np.zeros((2, 1, 25, 3))
    xyz[..., 2] = 3.0
    xyz[0, 0, 0, 0] = 50.0  # 50 m: outside the joint grid
    with pytest.raises(ValueError, match="joints outside"):
        rel.skeleton_text(xyz, [1])


def test_synth_scale_writes_the_chosen_files_and_the_missing_list(tmp_path):
    out = mp("synth", "--out", str(tmp_path), "--scale", "0.001", "--sources", "ntu", "--seed", "4").stdout
    folder = tmp_path / "ntu"
    files = sorted(folder.glob("*.skeleton"))
    missing = (folder / rel.MISSING_LIST).read_text().split()
    assert len(files) + len(missing) == round(0.001 * 114_480)
    assert f"files={len(files)}, missing={len(missing)}" in out and "MB/s" in out
    assert not {f.stem for f in files} & set(missing)
    assert set(missing) <= set(rel.release_names())
    digests = {hashlib.sha256(f.read_bytes()).hexdigest() for f in files}
    assert len(digests) == len(files)  # every file distinct
    for f in files[:20]:
        parsed = parse_skeleton_bytes(f.read_bytes(), f.name)
        people = 2 if int(f.stem[-3:]) in rel.MUTUAL else 1
        assert set(parsed.body_counts.tolist()) == {people} and 30 <= parsed.n_frames <= 300
        assert np.isfinite(parsed.joints).all() and parsed.xyz[..., 2].min() >= 1.0
    again = tmp_path / "again"
    mp("synth", "--out", str(again), "--scale", "0.001", "--sources", "ntu", "--seed", "4")
    assert [(f.name, f.read_bytes()) for f in files] == \
        [(f.name, f.read_bytes()) for f in sorted((again / "ntu").glob("*.skeleton"))]  # seeded: same bytes


@pytest.mark.parametrize("args,message", [
    (["--scale", "0.01"], "release-shaped data exists for humanact12, uestc, ntu, amass, babel, humanml3d, h36m, "
                          "expose so far"),  # the datasets' order (stages/datasets, their seed slots)
    (["--scale", "0.01", "--sources", "ntu", "xpose"], "asked for xpose"),
    (["--scale", "0", "--sources", "ntu"], "--scale must be in (0, 1]"),
    (["--scale", "1.5", "--sources", "ntu"], "--scale must be in (0, 1]"),
    (["--scale", "0.01", "--sources", "ntu", "--quirks"], "--quirks is for the --clips sets"),
])
def test_scale_errors_say_what_works(tmp_path, args, message):
    done = mp("synth", "--out", str(tmp_path), *args, check=False)
    assert done.returncode == 2 and message in done.stderr


def test_ntu60_names_are_the_first_seventeen_setups_and_sixty_actions(tmp_path):
    names = rel.release_names("ntu60")
    assert len(names) == len(set(names)) == 56_880
    assert {int(n[1:4]) for n in names} == set(range(1, 18)) and {int(n[-3:]) for n in names} == set(range(1, 61))
    assert {int(n[9:12]) for n in names} == set(range(1, 41))
    out = mp("synth", "--out", str(tmp_path), "--scale", "0.002", "--sources", "ntu", "--ntu60").stdout
    files = sorted((tmp_path / "ntu").glob("*.skeleton"))
    missing = (tmp_path / "ntu" / "NTU_RGBD_samples_with_missing_skeletons.txt").read_text().split()
    assert len(files) + len(missing) == round(0.002 * 56_880) and f"files={len(files)}" in out
    assert {f.stem for f in files} <= set(names) and not (tmp_path / "ntu" / rel.MISSING_LIST).exists()
    assert len(rel.release_names()) == 114_480  # the default release is still NTU-120
