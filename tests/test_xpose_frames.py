"""Frame extraction for ExPose: decoding, deterministic image writing, Kinect crop boxes, boxes.json."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import pytest

from stages.cli import add_command
from stages.synth.ntu_writer import synth_clip, write_skeleton_file
from stages.xpose.frames import (
    FramesError, crop_boxes, decode_video, expose_command, extract_image_folder, extract_sample, frame_name,
    read_image, write_frames,
)

W, H, N = 64, 36, 12
SAMPLE = "S001C003P001R001A050"  # a front view (C003 R001)


def colour(i: int) -> tuple[int, int, int]:
    """The flat RGB colour of synthetic frame i."""
    return (i * 20, 255 - i * 20, (i * 53) % 256)


def write_video(path: Path, frames: int = N, size: tuple[int, int] = (W, H)) -> Path:
    import cv2

    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    assert out.isOpened()
    for i in range(frames):
        rgb = np.zeros((size[1], size[0], 3), np.uint8)
        rgb[:] = colour(i)
        out.write(rgb[:, :, ::-1].copy())  # OpenCV writes BGR
    out.release()
    return path


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return write_video(tmp_path / f"{SAMPLE}_rgb.avi")


@pytest.fixture
def ntu_pair(tmp_path: Path, video: Path) -> tuple[Path, Path]:
    skel = tmp_path / f"{SAMPLE}.skeleton"
    write_skeleton_file(skel, synth_clip(N, people=2, seed=1))
    return video, skel


# -- decoding -----------------------------------------------------------------------------------------
def test_decode_stride_ids_and_colours(video: Path):
    ids, frames = decode_video(video, 4)
    assert ids.tolist() == [0, 4, 8]
    assert frames.shape == (3, H, W, 3) and frames.dtype == np.uint8
    for i, frame in zip(ids, frames):
        assert np.abs(frame.reshape(-1, 3).mean(0) - colour(int(i))).max() < 6  # RGB order, MJPG tolerance


def test_decode_start_and_max_frames(video: Path):
    assert decode_video(video, 4, start=1)[0].tolist() == [1, 5, 9]
    assert decode_video(video, 3, max_frames=2)[0].tolist() == [0, 3]
    assert decode_video(video, 1)[0].tolist() == list(range(N))


def test_decode_errors_name_the_file(tmp_path: Path, video: Path):
    with pytest.raises(FramesError, match="missing.avi: no such video"):
        decode_video(tmp_path / "missing.avi", 4)
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video" * 50)
    with pytest.raises(FramesError, match="junk.avi"):
        decode_video(junk, 4)
    with pytest.raises(FramesError, match="no frame at ids 20"):
        decode_video(video, 4, start=20)
    with pytest.raises(ValueError, match="stride"):
        decode_video(video, 0)


# -- writing ------------------------------------------------------------------------------------------
def test_write_frames_names_roundtrip_and_deterministic_bytes(tmp_path: Path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(2, H, W, 3), dtype=np.uint8)
    a = write_frames(frames, [0, 12], "S001C001P001R001A001", tmp_path / "a")
    b = write_frames(frames, [0, 12], "S001C001P001R001A001", tmp_path / "b")
    assert [os.path.basename(p) for p in a] == ["S001C001P001R001A001_00000.png", "S001C001P001R001A001_00012.png"]
    for pa, pb, frame in zip(a, b, frames):
        assert Path(pa).read_bytes() == Path(pb).read_bytes()
        assert np.array_equal(read_image(pa), frame)  # PNG is lossless
    assert sorted(os.listdir(tmp_path / "a")) == [os.path.basename(p) for p in a]  # no temporary files left
    write_frames(frames[::-1], [0, 12], "S001C001P001R001A001", tmp_path / "a")  # replaces atomically
    assert np.array_equal(read_image(a[0]), frames[1])
    assert frame_name("X", 7, "jpg") == "X_00007.jpg"


def test_write_frames_rejects_bad_input(tmp_path: Path):
    with pytest.raises(ValueError, match="uint8 RGB"):
        write_frames(np.zeros((1, 4, 4), np.uint8), [0], "s", tmp_path)
    with pytest.raises(ValueError, match="2 frames but 1 frame ids"):
        write_frames(np.zeros((2, 4, 4, 3), np.uint8), [0], "s", tmp_path)
    with pytest.raises(ValueError, match="unknown image format"):
        write_frames(np.zeros((1, 4, 4, 3), np.uint8), [0], "s", tmp_path, fmt="gif")


# -- boxes --------------------------------------------------------------------------------------------
def test_crop_boxes_margin_missing_joints_clipping_scale():
    xy = np.full((3, 2, 25, 2), np.nan)  # (P, F, J, 2)
    xy[0, :, :, 0] = np.linspace(100, 300, 25)  # x 100..300, y 200..600: 200 x 400 box
    xy[0, :, :, 1] = np.linspace(200, 600, 25)
    xy[0, 1, 3] = (5000.0, 5000.0)  # an outlier joint in frame 1 ...
    xy[0, 1, 3] = np.nan  # ... made missing: ignored
    xy[0, 1, 4] = (0.0, 0.0)  # an all-zero joint: ignored
    xy[1, 0] = np.stack([np.linspace(1800, 1900, 25), np.linspace(1000, 1050, 25)], -1)  # near the corner
    boxes = crop_boxes(xy, margin=0.1)
    assert boxes.shape == (2, 3, 4)
    np.testing.assert_allclose(boxes[0, 0], [80, 160, 320, 640])
    np.testing.assert_allclose(boxes[1, 0], [80, 160, 320, 640])
    np.testing.assert_allclose(boxes[0, 1], [1790, 995, 1910, 1055])  # inside
    big = crop_boxes(xy, margin=0.5)
    np.testing.assert_allclose(big[0, 1], [1750, 975, 1920, 1075])  # clipped at 1920
    assert np.isnan(boxes[1, 1]).all() and np.isnan(boxes[:, 2]).all()  # absent bodies
    np.testing.assert_allclose(crop_boxes(xy, margin=0.1, scale=0.5)[0, 0], [40, 80, 160, 320])
    np.testing.assert_allclose(crop_boxes(xy, margin=0.1, scale=(0.5, 0.25))[0, 0], [40, 40, 160, 160])


def test_crop_boxes_single_joint_or_offscreen_is_nan():
    xy = np.full((1, 2, 25, 2), np.nan)
    xy[0, 0, 0] = (500.0, 500.0)  # one joint: no area
    xy[0, 1, :2] = [(-300.0, 10.0), (-200.0, 50.0)]  # left of the image
    assert np.isnan(crop_boxes(xy)).all()


# -- one sample ---------------------------------------------------------------------------------------
def test_extract_sample_writes_frames_and_boxes(tmp_path: Path, ntu_pair):
    from stages.readers.ntu import read_ntu

    video, skel = ntu_pair
    res = extract_sample(video, skel, tmp_path / "out")
    folder = tmp_path / "out" / SAMPLE
    assert res["skipped"] is False and res["frame_ids"] == [0, 4, 8] and res["bodies"] == 2
    assert sorted(os.listdir(folder)) == [f"{SAMPLE}_{i:05d}.png" for i in (0, 4, 8)] + ["boxes.json"]
    text = (folder / "boxes.json").read_text()
    record = json.loads(text)
    assert text == json.dumps(record, sort_keys=True, separators=(",", ":")) + "\n"  # canonical
    assert record["settings"]["stride"] == 4 and record["image_size"] == [W, H]
    assert record["video"]["sha256"] == __import__("hashlib").sha256(video.read_bytes()).hexdigest()
    assert sorted(record["boxes"]) == ["00000", "00004", "00008"]
    clip = read_ntu(skel)
    want = crop_boxes(clip.channels["color_xy"], scale=(W / 1920, H / 1080))[8]
    np.testing.assert_allclose(np.array(record["boxes"]["00008"]), want, atol=1e-3)
    assert np.isfinite(want).all() and (want[:, 2:] > want[:, :2]).all()
    assert all(len(v) == 2 for v in record["boxes"].values())
    first = read_image(folder / f"{SAMPLE}_00004.png")
    assert np.abs(first.reshape(-1, 3).mean(0) - colour(4)).max() < 6


def test_extract_sample_is_idempotent(tmp_path: Path, ntu_pair):
    video, skel = ntu_pair
    extract_sample(video, skel, tmp_path / "out")
    folder = tmp_path / "out" / SAMPLE
    stamps = {n: os.stat(folder / n).st_mtime_ns for n in os.listdir(folder)}
    again = extract_sample(video, skel, tmp_path / "out")
    assert again["skipped"] is True and again["frame_ids"] == [0, 4, 8]
    assert {n: os.stat(folder / n).st_mtime_ns for n in os.listdir(folder)} == stamps
    other = extract_sample(video, skel, tmp_path / "out", stride=6)  # new settings: redone, old frames removed
    assert other["skipped"] is False and other["frame_ids"] == [0, 6]
    assert sorted(os.listdir(folder)) == [f"{SAMPLE}_00000.png", f"{SAMPLE}_00006.png", "boxes.json"]
    write_skeleton_file(skel, synth_clip(N, people=1, seed=3))  # new input bytes: redone
    assert extract_sample(video, skel, tmp_path / "out", stride=6)["bodies"] == 1


def test_extract_sample_view_filter(tmp_path: Path, video: Path):
    skel = tmp_path / "S001C001P001R001A050.skeleton"
    write_skeleton_file(skel, synth_clip(N, seed=1))
    assert extract_sample(video, skel, tmp_path / "out") is None
    assert not (tmp_path / "out").exists()
    vid = write_video(tmp_path / "S001C001P001R001A050_rgb.avi")
    assert extract_sample(vid, skel, tmp_path / "out", views=("C001R001",))["frames"] == 3
    assert extract_sample(vid, skel, tmp_path / "out2", views=None)["frames"] == 3


def test_extract_sample_frame_count_mismatch(tmp_path: Path, video: Path):
    skel = tmp_path / f"{SAMPLE}.skeleton"
    write_skeleton_file(skel, synth_clip(N - 1, seed=1))  # one frame short: a note, ids < 11
    res = extract_sample(video, skel, tmp_path / "out", stride=5)
    assert res["frame_ids"] == [0, 5, 10] and "video has 12 frames, skeleton 11" in res["notes"][0]
    write_skeleton_file(skel, synth_clip(N - 5, seed=1))
    with pytest.raises(FramesError, match="12 video frames but .* 7 skeleton frames"):
        extract_sample(video, skel, tmp_path / "out2")
    assert not os.listdir(tmp_path / "out2" / SAMPLE)  # nothing half-written left behind


def test_extract_sample_errors(tmp_path: Path, ntu_pair):
    video, skel = ntu_pair
    with pytest.raises(FramesError, match="nope_rgb.avi: no such video file"):
        extract_sample(tmp_path / "nope_rgb.avi", skel, tmp_path / "out")
    wrong = write_video(tmp_path / "S002C003P001R001A050_rgb.avi", frames=2)
    with pytest.raises(FramesError, match="named for sample S002C003P001R001A050"):
        extract_sample(wrong, skel, tmp_path / "out")
    junk = tmp_path / f"{SAMPLE}.avi"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(FramesError, match=f"{SAMPLE}.avi"):
        extract_sample(junk, skel, tmp_path / "out")


# -- HumanAct12 folders, ExPose command, CLI -----------------------------------------------------------
def test_extract_image_folder_numeric_order(tmp_path: Path):
    src = tmp_path / "src"
    src.mkdir()
    numbers = [9, 10, 100, 1, 2, 11, 0]  # listdir/lexicographic order would put 10 and 100 before 2
    for n in numbers:
        px = np.full((8, 6, 3), n, np.uint8)
        write_frames([px], [0], "tmp", src)
        os.replace(src / "tmp_00000.png", src / f"frame_{n}.png")
    (src / "notes.txt").write_text("ignored")
    res = extract_image_folder(src, "P01G01R01F0001T0064A0101", tmp_path / "out", stride=2)
    assert res["frame_ids"] == [0, 2, 4, 6] and res["source_frames"] == 7 and not res["skipped"]
    got = [int(read_image(p)[0, 0, 0]) for p in res["files"]]
    assert got == [0, 2, 10, 100]  # sorted numbers 0 1 2 9 10 11 100, every 2nd
    index = json.loads((tmp_path / "out" / "P01G01R01F0001T0064A0101" / "frames.json").read_text())
    assert index["sources"]["00004"]["file"] == "frame_10.png"
    assert extract_image_folder(src, "P01G01R01F0001T0064A0101", tmp_path / "out", stride=2)["skipped"]
    (src / "frame_x.png").write_bytes(b"")
    with pytest.raises(FramesError, match="frame_x.png: no frame number"):
        extract_image_folder(src, "s", tmp_path / "out", stride=2)


def test_expose_command():
    assert expose_command("/d/frames", "/d/expose", "S001C003P001R001A050") == (
        "python demo.py --image-folder /d/frames/S001C003P001R001A050 --exp-cfg data/conf.yaml "
        "--output-folder /d/expose/S001C003P001R001A050 --save-params True")
    assert expose_command("/d/frames", "/d/my out") == (
        "python demo.py --image-folder /d/frames/\"$sample\" --exp-cfg data/conf.yaml "
        "--output-folder '/d/my out'/\"$sample\" --save-params True")


def test_cli_extract_frames(tmp_path: Path, ntu_pair, capsys):
    video, skel = ntu_pair
    (tmp_path / "skel").mkdir()
    (tmp_path / "vid").mkdir()
    os.replace(skel, tmp_path / "skel" / skel.name)
    os.replace(video, tmp_path / "vid" / video.name)
    write_skeleton_file(tmp_path / "skel" / "S001C002P001R001A050.skeleton", synth_clip(N, seed=2))  # other view
    write_skeleton_file(tmp_path / "skel" / "S001C002P001R002A050.skeleton", synth_clip(N, seed=2))  # no video
    parser = argparse.ArgumentParser()
    add_command(parser.add_subparsers(), "xpose", "extract-frames")
    args = parser.parse_args(["extract-frames", "--videos", str(tmp_path / "vid"), "--skeletons",
                              str(tmp_path / "skel"), "--out", str(tmp_path / "out")])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "1 extracted, 0 up to date, 1 other view, 1 no video, 0 failed" in out
    assert (tmp_path / "out" / SAMPLE / "boxes.json").is_file()
    assert args.func(args) == 0
    assert "0 extracted, 1 up to date" in capsys.readouterr().out
    bad = "S001C003P002R001A050"  # a video far shorter than its skeleton
    write_skeleton_file(tmp_path / "skel" / f"{bad}.skeleton", synth_clip(N, seed=2))
    write_video(tmp_path / "vid" / f"{bad}_rgb.avi", frames=4)
    args = parser.parse_args(["extract-frames", "--videos", str(tmp_path / "vid"), "--skeletons",
                              str(tmp_path / "skel"), "--out", str(tmp_path / "out"), "--jobs", "2"])
    assert args.func(args) == 1
    out = capsys.readouterr().out
    assert "4 video frames but" in out and "0 extracted, 1 up to date, 1 other view, 1 no video, 1 failed" in out
