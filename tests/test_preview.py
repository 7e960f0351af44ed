"""Skeleton previews: camera fit, pixel determinism (in process and in a fresh one), hands, actors,
animation and contact-sheet files, the ``preview`` stages in a DAG and ``motionpipe preview``."""

from __future__ import annotations

import io
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SHARED, motionpipe

from schemas.clip import FRAMES
from schemas.skeletons import get_skeleton
from stages.preview import clip_view, frames_digest, render_view, select_frames, view_from_joints
from stages.preview.camera import fit_camera, to_canonical
from stages.preview.render import PALETTE, hand_mask, render_frames
from stages.preview.writers import (contact_sheet, encode_animation, png_bytes, sheet_indices, write_exr, write_mp4,
                                    write_png)
from stages.steps.previews import PreviewParams, class_groups, class_key, parse_size, render_preview


def rest_joints(skeleton: str = "smpl24") -> np.ndarray:
    """(J, 3) rest positions (y up, feet near 0) from the default offsets."""
    from stages.body.models import default_rest_offsets

    offsets, parents = default_rest_offsets(skeleton), get_skeleton(skeleton).parents
    pos = np.zeros_like(offsets)
    for j, p in enumerate(parents):
        pos[j] = offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def moving(skeleton: str = "smpl24", frames: int = 24, actors: int = 1) -> np.ndarray:
    """(P, T, J, 3): the rest pose walking along x and swaying, one copy per actor, 1.2 m apart."""
    rest = rest_joints(skeleton)
    t = np.arange(frames)[:, None, None] / 20.0
    sway = 0.05 * np.sin(2 * np.pi * t + np.arange(len(rest))[None, :, None] * 0.3)
    one = rest[None] + sway + np.array([0.8, 0.0, 0.0]) * t
    return np.stack([one + np.array([0.0, 0.0, 1.2 * p]) for p in range(actors)]).astype(np.float32)


def record(joints: np.ndarray, skeleton: str = "smpl24", frame: str = "canonical", label=("walk", 1)) -> dict:
    return {"joints": joints, "valid": np.ones(joints.shape[:2], bool),
            "meta": {"clip_id": "c0", "source": "test", "fps": 20.0, "skeleton": skeleton,
                     "frame": {"tag": frame, "to_canonical": FRAMES[frame]},
                     "labels": [{"space": "toy", "id": label[1], "name": label[0]}]}}


# -- camera ----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["pinhole", "ortho"])
@pytest.mark.parametrize("frame", ["canonical", "kinect_camera"])
def test_camera_keeps_the_whole_clip_in_the_frame(kind, frame):
    pts = moving(frames=40).reshape(-1, 3) + (np.array([0.0, 0.0, 3.0]) if frame == "kinect_camera" else 0.0)
    cam = fit_camera(pts, 320, 240, frame_tag=frame, kind=kind)
    uv, depth = cam.project(pts)
    assert (depth > 0).all()
    assert (uv[:, 0] >= 0).all() and (uv[:, 0] < 320).all() and (uv[:, 1] >= 0).all() and (uv[:, 1] < 240).all()
    # tight: the clip fills a good part of the frame on at least one axis
    assert max(np.ptp(uv[:, 0]) / 320, np.ptp(uv[:, 1]) / 240) > 0.6
    forward = cam.basis()[2]
    assert (forward[2] > 0) == (frame == "kinect_camera")  # Kinect: from the sensor's side; else the body's front
    assert forward[1] < 0  # looking down a little: the floor is visible


def test_frames_are_put_in_the_canonical_frame_so_up_is_y():
    z_up = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.7]])  # a 1.7 m tall segment in a z-up world
    canon = to_canonical(z_up, FRAMES["z_up"])
    np.testing.assert_allclose(canon[1] - canon[0], [0.0, 1.7, 0.0], atol=1e-12)
    hml = to_canonical(np.array([[1.0, 2.0, 3.0]]), FRAMES["humanml3d"])
    np.testing.assert_allclose(hml, [[-1.0, 2.0, -3.0]])
    view = clip_view(record(moving()[..., [0, 2, 1]], frame="z_up"))  # height stored along z
    assert view.floor_y() is not None and np.ptp(view.joints[..., 1]) > 1.2  # height is along y now


def test_bare_joint_arrays_get_a_guessed_skeleton_and_frame():
    view = view_from_joints(moving("smplh52", frames=5)[0])
    assert view.skeleton == "smplh52" and view.joints.shape == (5, 1, 52, 3)
    assert view.parents.tolist() == list(get_skeleton("smplh52").parents)
    two = view_from_joints(moving(frames=5, actors=2), frame="z_up", skeleton="smpl24")
    assert two.joints.shape == (5, 2, 24, 3) and two.frame == "z_up"
    assert (view_from_joints(np.zeros((3, 7, 3))).parents == -1).all()  # unknown layout: dots only
    with pytest.raises(ValueError, match=r"expected \(T, J, 3\)"):
        view_from_joints(np.zeros((3, 7)))


# -- rendering --------------------------------------------------------------------------------

def test_render_is_pixel_deterministic_in_process_and_in_a_fresh_process():
    view = clip_view(record(moving("smplh52", frames=16, actors=2), "smplh52"))
    first = render_view(view, 160, 120, with_depth=True)
    second = render_view(view, 160, 120, with_depth=True)
    assert first.frames.shape == (16, 120, 160, 3) and first.frames.dtype == np.uint8
    assert frames_digest(first.frames) == frames_digest(second.frames)
    np.testing.assert_array_equal(first.depth, second.depth)
    code = ("import sys; sys.path[:0] = [sys.argv[1], sys.argv[1] + '/tests']; import test_preview as t; "
            "from stages.preview import clip_view, render_view, frames_digest; "
            "v = clip_view(t.record(t.moving('smplh52', frames=16, actors=2), 'smplh52')); "
            "print(frames_digest(render_view(v, 160, 120).frames))")
    fresh = subprocess.run([sys.executable, "-c", code, str(REPO)], capture_output=True, text=True, cwd=REPO)
    assert fresh.returncode == 0, fresh.stderr
    assert fresh.stdout.strip() == frames_digest(first.frames)


def test_actors_get_distinct_colours_and_the_depth_marks_the_bones():
    view = clip_view(record(moving(frames=4, actors=2)))
    out = render_view(view, 320, 240, with_depth=True)
    pixels = out.frames.reshape(-1, 3)
    for colour in PALETTE[:2]:  # centre-line bones (spine) have the actor's own colour
        distance = np.abs(pixels.astype(int) - np.asarray(colour)).sum(axis=1)
        assert (distance < 40).sum() > 20, f"actor colour {colour} not drawn"
    drawn = np.isfinite(out.depth)
    assert 0.005 < drawn.mean() < 0.3 and (out.depth[drawn] > 0).all()


def test_hands_are_drawn_thinner_than_the_body():
    assert hand_mask(get_skeleton("smplh52").names).sum() == 30
    assert hand_mask(get_skeleton("ntu25").names).sum() == 4  # hand tips and thumbs
    assert hand_mask(get_skeleton("smpl24").names).sum() == 0
    joints = moving("smplh52", frames=1)[0]
    parents = get_skeleton("smplh52").parents
    cam = fit_camera(joints, 320, 240)
    with_hands = render_frames(joints, parents, cam, hands=hand_mask(get_skeleton("smplh52").names)).frames
    thick = render_frames(joints, parents, cam).frames
    background = with_hands[0, 0, -1]
    assert (with_hands != background).any(axis=-1).sum() < (thick != background).any(axis=-1).sum()


def test_invalid_actor_frames_are_not_drawn():
    joints = moving(frames=2)
    rec = record(joints)
    rec["valid"] = np.array([[True, False]])
    out = render_view(clip_view(rec), 160, 120).frames
    nan = record(joints.copy())
    nan["joints"][0, 1] = np.nan  # non-finite joints count as absent too
    np.testing.assert_array_equal(render_view(clip_view(nan), 160, 120).frames, out)
    near_actor = np.abs(out.astype(int) - np.asarray(PALETTE[0])).sum(axis=-1) < 40
    assert near_actor[0].sum() > 10 and near_actor[1].sum() == 0  # frame 2: grid and text only


def test_select_frames_and_sheet_indices():
    assert select_frames(100, 60).tolist() == list(range(0, 100, 2))
    assert select_frames(10, 0).tolist() == list(range(10))
    assert select_frames(10, 0, stride=3).tolist() == [0, 3, 6, 9]
    assert sheet_indices(50, 8)[0] == 0 and sheet_indices(50, 8)[-1] == 49 and len(sheet_indices(50, 8)) == 8
    assert sheet_indices(3, 8) == [0, 1, 2]


# -- files ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rendered():
    return render_view(clip_view(record(moving(frames=12))), 160, 120, with_depth=True)


def test_contact_sheet_dimensions(tmp_path, rendered):
    import OpenImageIO as oiio

    sheet = contact_sheet(rendered.frames[:7], columns=4, gap=2)
    assert sheet.shape == (2 * 120 + 2, 4 * 160 + 3 * 2, 3)
    np.testing.assert_array_equal(sheet[122:242, 162:322], rendered.frames[5])
    write_png(tmp_path / "s.png", sheet)
    assert (tmp_path / "s.png").read_bytes() == png_bytes(sheet)
    back = oiio.ImageInput.open(str(tmp_path / "s.png"))
    assert (back.spec().width, back.spec().height, back.spec().nchannels) == (646, 242, 3)
    np.testing.assert_array_equal(back.read_image("uint8"), sheet)
    back.close()


def test_exr_sheet_has_rgb_and_depth_and_stable_bytes(tmp_path, rendered):
    import OpenImageIO as oiio

    rgb = contact_sheet(rendered.frames[:4], columns=2)
    z = contact_sheet(rendered.depth[:4], columns=2, fill=np.inf)
    write_exr(tmp_path / "a.exr", rgb, z)
    time.sleep(1.05)  # OpenImageIO would stamp the current second; the stamp is pinned
    write_exr(tmp_path / "b.exr", rgb, z)
    assert (tmp_path / "a.exr").read_bytes() == (tmp_path / "b.exr").read_bytes()
    back = oiio.ImageInput.open(str(tmp_path / "a.exr"))
    spec = back.spec()
    assert spec.channelnames == ("R", "G", "B", "Z") and (spec.width, spec.height) == (322, 242)
    pixels = back.read_image("float")
    back.close()
    np.testing.assert_array_equal(pixels[..., 3], z)
    np.testing.assert_allclose(pixels[..., :3], rgb / 255.0, atol=1e-6)


def test_animations_are_deterministic_and_decode_to_the_frames(tmp_path, rendered):
    import cv2
    from PIL import Image

    gif = encode_animation(rendered.frames, 10, "gif")
    assert gif == encode_animation(rendered.frames, 10, "gif") and gif[:6] == b"GIF89a"
    im = Image.open(io.BytesIO(gif))
    assert im.n_frames == 12
    im.seek(5)
    err = np.abs(np.asarray(im.convert("RGB"), int) - rendered.frames[5]).mean()
    assert err < 2.0  # one 255-colour palette, no dithering
    webp = encode_animation(rendered.frames, 10, "webp")
    assert webp == encode_animation(rendered.frames, 10, "webp") and webp[8:12] == b"WEBP"
    ok, anim = cv2.imdecodeanimation(np.frombuffer(webp, np.uint8))
    assert ok and len(anim.frames) == 12
    np.testing.assert_array_equal(anim.frames[3][..., :3][..., ::-1], rendered.frames[3])  # lossless
    write_mp4(tmp_path / "a.mp4", rendered.frames, 10)
    cap = cv2.VideoCapture(str(tmp_path / "a.mp4"))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 12


# -- stage helpers ----------------------------------------------------------------------------

def test_class_keys_and_groups():
    assert class_key({"space": "x", "id": 3, "name": "Walk / Run"}) == "class-003-walk-run"
    assert class_key({"space": "x", "id": "a12", "name": ""}) == "class-a12"
    assert class_key(None) == "class-none"
    groups = class_groups(["class-001-walk/b", "class-001-walk/a", "class-002-jump/c/d"], PreviewParams())
    assert groups == {"class-001-walk": ["class-001-walk/b", "class-001-walk/a"],
                      "class-002-jump": ["class-002-jump/c/d"]}
    assert parse_size("64x48") == (64, 48)
    with pytest.raises(ValueError, match="WxH"):
        parse_size("big")


def test_render_preview_record_meta():
    out = render_preview(record(moving(frames=30)), PreviewParams(size="96x72", max_frames=10, frames=4))
    meta = out["meta"]
    assert meta["frames"] == 10 and meta["stride"] == 3 and meta["fps"] == pytest.approx(20.0 / 3)
    assert meta["sheet_frames"] == [0, 9, 18, 27] and (meta["width"], meta["height"]) == (96, 72)
    assert meta["label"] == "walk" and meta["class_id"] == 1 and len(meta["sha256"]) == 64
    assert bytes(out["gif"][:6]) == b"GIF89a" and bytes(out["sheet_png"][1:4]) == b"PNG"


# -- the stages in a DAG, and the command -----------------------------------------------------

DAG = '''"""Test DAG: HumanAct12 raw clips and their previews."""
from pipeline import Dag, Source
from stages.datasets import humanact12 as s
from stages.steps.previews import preview_stages

_previews = preview_stages("preview_ha", "humanact12_clip")
dag = Dag("preview_test", sources=[Source("humanact12", pattern="*.npy")], stages=[s.humanact12_clip, *_previews])
'''


def make_ws(root: Path, raw: Path, executor: str) -> Path:
    root.mkdir()
    (root / "preview_test_dag.py").write_text(DAG)
    (root / "pipeline.toml").write_text(
        f'[engine]\npython_path = ["."]\n[run]\ndag = "preview_test_dag:dag"\n[executor]\nkind = "{executor}"\n'
        f'workers = 2\n[sources.humanact12]\npath = "{raw / "humanact12"}"\n'
        '[params.preview_ha]\nsize = "120x90"\nmax_frames = 20\n')
    return root


@pytest.fixture(scope="module")
def workspaces(tmp_path_factory):
    base = tmp_path_factory.mktemp("preview")
    motionpipe("synth", "--out", str(base / "raw"), "--sources", "humanact12", "--clips", "8", "--seed", "3")
    serial, process = make_ws(base / "a", base / "raw", "serial"), make_ws(base / "b", base / "raw", "process")
    for ws in (serial, process):
        motionpipe("-C", str(ws), "run")
    return serial, process


def outputs(ws: Path, stage: str) -> dict:
    from pipeline.workspace import Workspace

    return Workspace.open(ws).read_outputs(stage)


def test_preview_stage_renders_the_first_clip_of_each_class_and_is_deterministic(workspaces):
    serial, process = workspaces
    clips = outputs(serial, "humanact12_clip")
    previews = outputs(serial, "preview_ha")
    classes = {}
    for cid in clips:
        lab = clips[cid]["meta"]["labels"][0]
        classes.setdefault(class_key(lab), []).append(cid)
    assert sorted(previews) == sorted(classes) and len(previews) >= 2
    for key, members in classes.items():
        meta = previews[key]["meta"]
        assert meta["clip"] == min(members) and meta["clips_in_class"] == len(members)
        assert meta["frames"] <= 20 and (meta["width"], meta["height"]) == (120, 90)
    # process workers and a second store give the same bytes
    assert outputs(serial, "preview_ha").digests == outputs(process, "preview_ha").digests
    assert "no-op" in motionpipe("-C", str(serial), "run").stdout


def test_preview_command_from_the_workspace_and_from_a_npy(workspaces, tmp_path):
    serial, _ = workspaces
    clip = sorted(outputs(serial, "humanact12_clip"))[0]
    out = motionpipe("-C", str(serial), "preview", clip, "-o", str(tmp_path / "a.png"), "--size", "80x60",
                     "--frames", "6", "--columns", "3")
    assert f"{clip} (smpl24, 1 actor(s)), 6 of" in out.stdout
    import OpenImageIO as oiio

    spec = oiio.ImageInput.open(str(tmp_path / "a.png")).spec()
    assert (spec.width, spec.height) == (3 * 80 + 2 * 2, 2 * 60 + 2)
    bad = motionpipe("-C", str(serial), "preview", clip[:-1], check=False)
    assert bad.returncode == 2 and f"no clip {clip[:-1]!r}" in bad.stderr and clip in bad.stderr
    np.save(tmp_path / "j.npy", moving("smpl24", frames=10)[0])
    again = [motionpipe("preview", str(tmp_path / "j.npy"), "-o", str(tmp_path / f"j{i}.gif")) for i in range(2)]
    assert "j (smpl24, 1 actor(s)), 10 of 10 frames" in again[0].stdout
    assert (tmp_path / "j0.gif").read_bytes() == (tmp_path / "j1.gif").read_bytes()
    assert again[0].stdout.split("sha256 ")[1] == again[1].stdout.split("sha256 ")[1]


def test_real_ntu_sample_renders_inside_the_frame():
    sample = SHARED / "samples" / "ntu" / "S001C001P001R001A011.skeleton"
    if not sample.exists():
        pytest.skip(f"{sample} is absent (../shared)")
    from stages.readers.ntu import read_ntu

    view = clip_view(read_ntu(sample).validate().to_record())
    assert view.frame == "kinect_camera"
    out = render_view(view, 160, 120, indices=select_frames(view.frames, 8))
    assert out.frames.shape[0] == 8 and len(np.unique(out.frames.reshape(-1, 3), axis=0)) > 10
