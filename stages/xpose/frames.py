"""Frame extraction for users who run ExPose themselves (NTU RGB videos, HumanAct12 image folders).

* ``decode_video``: OpenCV, sequential (grab every frame, retrieve every ``stride``-th; no seeking),
  RGB uint8 frames with their 0-based video frame ids.
* ``write_frames``: OpenImageIO, ``<sample>_<frame id:05d>.png`` (the naming the ExPose reader
  relies on), atomic (temporary name + ``os.replace``) and byte-deterministic (pinned
  compression settings, no timestamps).
* ``crop_boxes``: per-frame boxes of each Kinect body from its joints' colour-image pixels.
* ``extract_sample``: one NTU sample -> ``out/<sample>/<sample>_<id>.png`` + ``boxes.json``
  (canonical JSON), skipped when ``boxes.json`` already records the same inputs and settings.
* ``extract_image_folder``: HumanAct12 (PHSPD view-2) frame folders, natural numeric order.
* ``expose_command`` / ``extract_frames_arguments``, ``cmd_extract_frames``: the ExPose demo call and the
  ``extract-frames`` CLI.

NTU RGB video and skeleton are both 30 fps and correspond 1:1 by frame index (sources.md §1.2);
frames are extracted for ids below both lengths, and counts differing by more than
``MAX_FRAME_MISMATCH`` frames are an error.
"""

from __future__ import annotations

import itertools
import json
import os
import re
from typing import Any, Iterator

import numpy as np


KINECT_COLOR_SIZE = (1920, 1080)  # colorX/colorY pixel space (sources.md §1.2)
FRONT_VIEWS = ("C003R001", "C002R002")  # DSAG's "front facing samples" (models_dsag_umcvae.md §1.1)
MAX_FRAME_MISMATCH = 2
FORMAT = "motionpipe.xpose.frames/1"
PNG_COMPRESSION = 6  # pinned: identical bytes for identical pixels
JPEG_QUALITY = 95
_FORMATS = {"png": ("png", "png"), "jpg": ("jpeg", "jpg")}  # fmt -> (OpenImageIO format, extension)
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_EXTENSIONS = (".avi", ".mp4", ".mkv", ".mov")
_NTU_IN_NAME = re.compile(r"S\d{3}C\d{3}P\d{3}R\d{3}A\d{3}")


class FramesError(ValueError):
    """A video, image or skeleton cannot be used; the message names the file and why."""


# -- decoding ---------------------------------------------------------------------------------------
class _VideoFrames:
    """Iterate ``(frame id, RGB frame)`` of a video sequentially; ``total`` counts grabbed frames."""

    def __init__(self, path: str, stride: int, start: int = 0, max_frames: int | None = None,
                 count_all: bool = False):
        if not isinstance(stride, (int, np.integer)) or stride < 1:
            raise ValueError(f"{path}: stride must be a positive integer, got {stride!r}")
        if start < 0 or (max_frames is not None and max_frames < 1):
            raise ValueError(f"{path}: start must be >= 0 and max_frames >= 1 (got {start}, {max_frames})")
        self.path, self.stride, self.start = path, int(stride), start
        self.max_frames, self.count_all = max_frames, count_all
        self.total = 0

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        import cv2

        if not os.path.isfile(self.path):
            raise FramesError(f"{self.path}: no such video file")
        cap = cv2.VideoCapture(self.path)
        if not cap.isOpened():
            raise FramesError(f"{self.path}: OpenCV cannot open this video (not a video, or no decoder for it)")
        kept = 0
        try:
            while True:
                full = self.max_frames is not None and kept >= self.max_frames
                if (full and not self.count_all) or not cap.grab():
                    break
                i = self.total
                self.total += 1
                if full or i < self.start or (i - self.start) % self.stride:
                    continue
                ok, bgr = cap.retrieve()
                if not ok or bgr is None:
                    raise FramesError(f"{self.path}: frame {i} could not be decoded")
                kept += 1
                yield i, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        finally:
            cap.release()
        if self.total == 0:
            raise FramesError(f"{self.path}: decoded 0 frames (empty or unreadable video)")
        if kept == 0:
            raise FramesError(f"{self.path}: no frame at ids {self.start}, {self.start + self.stride}, ... "
                              f"(the video has {self.total} frames)")


def decode_video(path: str | os.PathLike, stride: int, *, start: int = 0,
                 max_frames: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Frames ``start, start + stride, ...`` (at most ``max_frames``) of a video.

    Returns ``frame_ids`` (N,) int64 (0-based video frame index) and ``frames`` (N, H, W, 3) uint8
    RGB. Raises ``FramesError`` naming the file when it cannot be opened or decodes no frame."""
    ids, frames = [], []
    for i, frame in _VideoFrames(os.fspath(path), stride, start, max_frames):
        ids.append(i)
        frames.append(frame)
    return np.asarray(ids, np.int64), np.stack(frames)


# -- writing ----------------------------------------------------------------------------------------
def frame_name(sample: str, frame_id: int, fmt: str = "png") -> str:
    """``<sample>_<frame id:05d>.<ext>``, the contract with the ExPose reader."""
    return f"{sample}_{int(frame_id):05d}.{_format(fmt)[1]}"


def _format(fmt: str) -> tuple[str, str]:
    try:
        return _FORMATS[fmt]
    except KeyError:
        raise ValueError(f"unknown image format {fmt!r}; known: {', '.join(_FORMATS)}") from None


def _check_sample(sample: str) -> str:
    if not sample or sample != os.path.basename(sample) or sample.startswith("."):
        raise ValueError(f"sample name {sample!r} must be a plain file name component")
    return sample


def _write_image(pixels: np.ndarray, path: str, fmt: str) -> None:
    import OpenImageIO as oiio

    oiio_format, _ = _format(fmt)
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
    if oiio_format == "png":
        spec.attribute("png:compressionLevel", PNG_COMPRESSION)
    else:
        spec.attribute("Compression", f"jpeg:{JPEG_QUALITY}")
    tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.{os.getpid()}.tmp")
    out = oiio.ImageOutput.create(oiio_format)
    if out is None:
        raise FramesError(f"{path}: OpenImageIO has no {oiio_format} writer ({oiio.geterror()})")
    try:
        if not out.open(tmp, spec) or not out.write_image(np.ascontiguousarray(pixels)):
            raise FramesError(f"{path}: OpenImageIO could not write the image ({out.geterror()})")
        out.close()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_frames(frames, frame_ids, sample: str, out_dir: str | os.PathLike, *, fmt: str = "png") -> list[str]:
    """Write RGB uint8 frames (N, H, W, 3) as ``out_dir/<sample>_<id:05d>.<fmt>``; returns the paths.

    ``fmt`` is ``"png"`` (compression level pinned) or ``"jpg"`` (quality 95). Writes are atomic
    and the bytes depend only on the pixels (and the OpenImageIO/libpng build)."""
    ids = [int(i) for i in np.asarray(frame_ids).reshape(-1)]
    if len(ids) != len(frames):
        raise ValueError(f"{sample}: {len(frames)} frames but {len(ids)} frame ids")
    _check_sample(sample)
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for i, frame in zip(ids, frames):
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"{sample} frame {i}: expected (H, W, 3) uint8 RGB, got {frame.shape} {frame.dtype}")
        path = os.path.join(out_dir, frame_name(sample, i, fmt))
        _write_image(frame, path, fmt)
        paths.append(path)
    return paths


def read_image(path: str | os.PathLike) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB with OpenImageIO (grey is repeated, alpha dropped)."""
    import OpenImageIO as oiio

    path = os.fspath(path)
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise FramesError(f"{path}: OpenImageIO cannot read this image ({buf.geterror()})")
    px = np.asarray(buf.get_pixels(oiio.UINT8))
    if buf.has_error or px.ndim != 3:
        raise FramesError(f"{path}: OpenImageIO cannot read this image ({buf.geterror()})")
    if px.shape[2] < 3:
        px = np.repeat(px[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(px[:, :, :3])


# -- boxes ------------------------------------------------------------------------------------------
def crop_boxes(color_xy: np.ndarray, *, margin: float = 0.15, image_size: tuple[int, int] = KINECT_COLOR_SIZE,
               scale=1.0) -> np.ndarray:
    """Boxes (F, P, 4) = (x0, y0, x1, y1) of each Kinect body from ``color_xy`` (P, F, 25, 2).

    ``color_xy`` is the NTU clip record's ``channels["color_xy"]`` (colour-image pixels, person
    major). Joints that are NaN/inf or exactly (0, 0) are ignored. Each side grows by ``margin``
    times the box's width (left/right) or height (top/bottom); the box is clipped to
    ``image_size`` (the colour image, 1920x1080) and then multiplied by ``scale`` (a number, or
    (sx, sy) = video size / 1920x1080). A body with no usable joint, or whose clipped box has no
    area (one joint, or entirely outside the image), gets a NaN box."""
    xy = np.asarray(color_xy, np.float64)
    if xy.ndim != 4 or xy.shape[-1] != 2:
        raise ValueError(f"crop_boxes: expected color_xy (P, F, J, 2), got {xy.shape}")
    ok = np.isfinite(xy).all(-1) & (xy != 0).any(-1)  # (P, F, J)
    lo = np.where(ok[..., None], xy, np.inf).min(axis=2)  # (P, F, 2)
    hi = np.where(ok[..., None], xy, -np.inf).max(axis=2)
    seen = ok.any(axis=2)
    lo[~seen], hi[~seen] = 0.0, 0.0
    size = hi - lo
    lo, hi = lo - margin * size, hi + margin * size
    limit = np.asarray(image_size, np.float64)
    lo, hi = np.clip(lo, 0, limit), np.clip(hi, 0, limit)
    sx, sy = np.broadcast_to(np.asarray(scale, np.float64), (2,))
    boxes = np.concatenate([lo, hi], axis=-1) * np.array([sx, sy, sx, sy])
    usable = seen & (hi > lo).all(-1)
    boxes[~usable] = np.nan
    return boxes.swapaxes(0, 1)


# -- one NTU sample ---------------------------------------------------------------------------------
def view_of(name: str | os.PathLike) -> str:
    """``"C003R001"``: camera and replication of an NTU sample name or path."""
    from stages.readers.ntu_naming import parse_ntu_name

    f = parse_ntu_name(name)
    return f"C{f.camera:03d}R{f.replication:03d}"


def _canonical_dump(value: Any, path: str) -> None:
    tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False) + "\n")
    os.replace(tmp, path)


def _load_json(path: str) -> dict | None:
    import json

    try:
        with open(path, encoding="utf-8") as f:
            value = json.load(f)
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _box_json(box: np.ndarray) -> list[float] | None:
    return None if not np.isfinite(box).all() else [round(float(v), 3) for v in box]


def _summary(record: dict, folder: str, skipped: bool) -> dict:
    return {"sample": record["sample"], "skipped": skipped, "dir": folder,
            "frames": len(record["files"]), "frame_ids": [int(k) for k in sorted(record["boxes"])],
            "files": [os.path.join(folder, n) for n in record["files"]], "notes": list(record["notes"]),
            "video_frames": record["video"]["frames"], "kinect_frames": record["skeleton"]["frames"],
            "bodies": record["bodies"]}


def extract_sample(video_path: str | os.PathLike, skeleton_path: str | os.PathLike, out_dir: str | os.PathLike, *,
                   stride: int = 4, views: tuple[str, ...] | list[str] | None = FRONT_VIEWS, fmt: str = "png",
                   margin: float = 0.15) -> dict | None:
    """Extract every ``stride``-th frame of one NTU sample for ExPose, with the Kinect crop boxes.

    Returns None when the sample's view (camera + replication, e.g. ``"C003R001"``) is not in
    ``views`` (``None``: every view). Else writes ``out_dir/<sample>/<sample>_<id:05d>.<fmt>`` and
    ``out_dir/<sample>/boxes.json`` and returns a summary (``sample, skipped, dir, frames,
    frame_ids, files, notes, video_frames, kinect_frames, bodies``). ``boxes.json`` (canonical
    JSON) maps each frame id (``"%05d"``) to one box per Kinect body (reader actor order; ``null``
    when absent) in video pixels, with the stride, sizes, margin and both inputs' sha256; when it
    already records the same inputs and settings and the frames exist, nothing is done
    (``skipped=True``)."""
    from stages.readers.paths import file_sha256
    from stages.readers.ntu import read_ntu
    from stages.readers.ntu_naming import parse_ntu_name

    video_path, skeleton_path, out_dir = os.fspath(video_path), os.fspath(skeleton_path), os.fspath(out_dir)
    sample = parse_ntu_name(skeleton_path).name
    if views is not None and view_of(sample) not in views:
        return None
    _format(fmt)
    for what, path in (("video", video_path), ("skeleton", skeleton_path)):
        if not os.path.isfile(path):
            raise FramesError(f"{path}: no such {what} file (sample {sample})")
    other = _NTU_IN_NAME.search(os.path.basename(video_path))
    if other and other.group(0) != sample:
        raise FramesError(f"{video_path}: the video is named for sample {other.group(0)}, not {sample}")
    folder = os.path.join(out_dir, sample)
    boxes_path = os.path.join(folder, "boxes.json")
    inputs = {"video": {"file": os.path.basename(video_path), "sha256": file_sha256(video_path)},
              "skeleton": {"file": os.path.basename(skeleton_path), "sha256": file_sha256(skeleton_path)}}
    settings = {"format": FORMAT, "stride": int(stride), "fmt": fmt, "margin": float(margin)}
    old = _load_json(boxes_path)
    if old is not None and old.get("settings") == settings and all(
            old.get(k, {}).get("sha256") == inputs[k]["sha256"] for k in inputs) and all(
            os.path.isfile(os.path.join(folder, n)) for n in old.get("files", [])):
        return _summary(old, folder, skipped=True)
    if os.path.exists(boxes_path):
        os.remove(boxes_path)  # an interrupted re-extraction must not look complete

    clip = read_ntu(skeleton_path)
    T = clip.frames
    os.makedirs(folder, exist_ok=True)
    written: list[str] = []
    ids: list[int] = []
    size = None
    video = _VideoFrames(video_path, stride, count_all=True)
    try:
        for i, frame in video:
            if i >= T:
                continue
            size = size or (frame.shape[1], frame.shape[0])
            written += write_frames([frame], [i], sample, folder, fmt=fmt)
            ids.append(i)
        notes = []
        if abs(video.total - T) > MAX_FRAME_MISMATCH:
            raise FramesError(f"{video_path}: {video.total} video frames but {skeleton_path} has {T} skeleton "
                              f"frames (more than {MAX_FRAME_MISMATCH} apart: not the same recording?)")
        if video.total != T:
            notes.append(f"video has {video.total} frames, skeleton {T}: frames from {min(video.total, T)} on "
                         f"are not extracted")
        if not ids:
            raise FramesError(f"{skeleton_path}: the skeleton has no frame (sample {sample})")
    except BaseException:
        for path in written:
            if os.path.exists(path):
                os.remove(path)
        raise
    keep = {os.path.basename(p) for p in written}
    for name in (old or {}).get("files", []):  # frames of an earlier extraction with other settings
        if name not in keep and os.path.isfile(os.path.join(folder, name)) and name.startswith(sample + "_"):
            os.remove(os.path.join(folder, name))
    scale = (size[0] / KINECT_COLOR_SIZE[0], size[1] / KINECT_COLOR_SIZE[1])
    boxes = crop_boxes(clip.channels["color_xy"], margin=margin, scale=scale)[ids]  # (N, P, 4)
    record = {"sample": sample, "settings": settings, **inputs,
              "image_size": list(size), "kinect_image_size": list(KINECT_COLOR_SIZE),
              "scale": [round(s, 9) for s in scale], "bodies": clip.actors,
              "body_ids": clip.source_meta.get("body_ids", []),
              "boxes": {f"{i:05d}": [_box_json(b) for b in row] for i, row in zip(ids, boxes)},
              "files": [os.path.basename(p) for p in written], "notes": notes}
    record["video"]["frames"] = video.total
    record["skeleton"]["frames"] = T
    _canonical_dump(record, boxes_path)
    return _summary(record, folder, skipped=False)


# -- HumanAct12 image folders -----------------------------------------------------------------------
def numeric_key(name: str) -> tuple[int, ...]:
    """The integers in a file name's stem, in order (``"view2_000123.png"`` -> (2, 123))."""
    return tuple(int(g) for g in re.findall(r"\d+", os.path.splitext(name)[0]))


def extract_image_folder(folder: str | os.PathLike, sample: str, out_dir: str | os.PathLike, *, stride: int = 4,
                         fmt: str = "png") -> dict:
    """Re-write every ``stride``-th image of a frame folder as ``out_dir/<sample>/<sample>_<id:05d>.<fmt>``.

    Images (``IMAGE_EXTENSIONS``) are ordered by the numbers in their names (natural order, not
    listing order); the frame id is the 0-based position in that order. ``frames.json`` records
    the source file of every frame id and their sha256; an identical earlier run is skipped."""
    from stages.readers.paths import file_sha256

    folder, out_dir = os.fspath(folder), os.fspath(out_dir)
    _check_sample(sample)
    _format(fmt)
    if not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"{folder}: stride must be a positive integer, got {stride!r}")
    if not os.path.isdir(folder):
        raise FramesError(f"{folder}: no such frame folder (sample {sample})")
    names = [n for n in os.listdir(folder) if n.lower().endswith(IMAGE_EXTENSIONS) and not n.startswith(".")]
    if not names:
        raise FramesError(f"{folder}: no image files ({', '.join(IMAGE_EXTENSIONS)}) for sample {sample}")
    keys = {}
    for n in names:
        key = numeric_key(n)
        if not key:
            raise FramesError(f"{folder}/{n}: no frame number in the file name")
        if key in keys:
            raise FramesError(f"{folder}: {keys[key]} and {n} have the same frame number {key}")
        keys[key] = n
    ordered = [keys[k] for k in sorted(keys)]
    picked = list(range(0, len(ordered), int(stride)))
    dest = os.path.join(out_dir, sample)
    index_path = os.path.join(dest, "frames.json")
    sources = {f"{i:05d}": {"file": ordered[i], "sha256": file_sha256(os.path.join(folder, ordered[i]))}
               for i in picked}
    record = {"format": FORMAT, "sample": sample, "stride": int(stride), "fmt": fmt,
              "source_frames": len(ordered), "sources": sources,
              "files": [frame_name(sample, i, fmt) for i in picked]}
    old = _load_json(index_path)
    done = old == record and all(os.path.isfile(os.path.join(dest, n)) for n in record["files"])
    if not done:
        if os.path.exists(index_path):
            os.remove(index_path)
        for i in picked:
            write_frames([read_image(os.path.join(folder, ordered[i]))], [i], sample, dest, fmt=fmt)
        _canonical_dump(record, index_path)
    return {"sample": sample, "skipped": done, "dir": dest, "frames": len(picked), "frame_ids": picked,
            "files": [os.path.join(dest, n) for n in record["files"]], "source_frames": len(ordered)}


# -- ExPose and the CLI -----------------------------------------------------------------------------
def expose_command(frames_dir: str | os.PathLike, out_dir: str | os.PathLike, sample: str | None = None) -> str:
    """The ExPose demo command (run from the ExPose checkout) for one sample folder.

    With ``sample`` None the sample is the shell variable ``$sample`` (for a loop over samples)."""
    import shlex

    frames_dir, out_dir = os.fspath(frames_dir), os.fspath(out_dir)
    if sample is None:
        image_folder = f'{shlex.quote(frames_dir)}/"$sample"'
        output_folder = f'{shlex.quote(out_dir)}/"$sample"'
    else:
        image_folder = shlex.quote(os.path.join(frames_dir, _check_sample(sample)))
        output_folder = shlex.quote(os.path.join(out_dir, sample))
    return (f"python demo.py --image-folder {image_folder} --exp-cfg data/conf.yaml "
            f"--output-folder {output_folder} --save-params True")


def _video_index(videos: str) -> dict[str, str]:
    """Sample name -> video path for ``<sample>.<ext>`` and NTU's ``<sample>_rgb.<ext>`` under ``videos``."""
    found: dict[str, str] = {}
    for root, dirs, files in os.walk(videos):
        dirs.sort()
        for fn in sorted(files):
            stem, ext = os.path.splitext(fn)
            if ext.lower() in VIDEO_EXTENSIONS:
                m = _NTU_IN_NAME.fullmatch(stem[:-4] if stem.endswith("_rgb") else stem)
                if m:
                    found.setdefault(m.group(0), os.path.join(root, fn))
    return found


def _progress(items, total: int, desc: str):
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(items, total=total, desc=desc, unit="sample")


def _extract_job(job: tuple, out: str, stride: int, fmt: str, views: tuple[str, ...] | None) -> tuple[str, str, str]:
    """One CLI job -> (sample, status, error message); top level so that worker processes can run it."""
    kind, sample, source, extra = job
    try:
        if kind == "ntu":
            if views is not None and view_of(sample) not in views:
                return sample, "other view", ""
            if extra is None:
                return sample, "no video", ""
            res = extract_sample(extra, source, out, stride=stride, views=views, fmt=fmt)
        else:
            res = extract_image_folder(source, sample, out, stride=stride, fmt=fmt)
    except ValueError as exc:
        return sample, "failed", str(exc)
    return sample, "up to date" if res["skipped"] else "extracted", ""


def cmd_extract_frames(args) -> int:
    """``motionpipe xpose extract-frames``: extract every sample found; 1 if any sample failed."""
    from stages.readers.ntu_naming import list_samples

    if not args.humanact12_frames and not (args.videos and args.skeletons):
        raise FramesError("extract-frames: give --videos and --skeletons (NTU), or --humanact12-frames")
    if args.jobs < 1:
        raise FramesError(f"extract-frames: --jobs must be >= 1, got {args.jobs}")
    views = None if [v.lower() for v in args.views] == ["all"] else tuple(args.views)
    jobs: list[tuple] = []
    if args.videos and args.skeletons:
        for path in (args.videos, args.skeletons):
            if not os.path.isdir(path):
                raise FramesError(f"{path}: no such folder")
        index = _video_index(args.videos)
        for rel in list_samples(args.skeletons):
            sample = os.path.basename(rel)[:-len(".skeleton")]
            jobs.append(("ntu", sample, os.path.join(args.skeletons, rel), index.get(sample)))
    if args.humanact12_frames:
        if not os.path.isdir(args.humanact12_frames):
            raise FramesError(f"{args.humanact12_frames}: no such folder")
        for name in sorted(os.listdir(args.humanact12_frames)):
            if os.path.isdir(os.path.join(args.humanact12_frames, name)) and not name.startswith("."):
                jobs.append(("humanact12", name, os.path.join(args.humanact12_frames, name), None))
    counts = {"extracted": 0, "up to date": 0, "other view": 0, "no video": 0, "failed": 0}
    run = (args.out, args.stride, args.fmt, views)
    pool = None
    if args.jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: OpenCV and OpenImageIO hold threads a fork would copy mid-flight
        pool = ProcessPoolExecutor(max_workers=args.jobs, mp_context=multiprocessing.get_context("spawn"))
        results = pool.map(_extract_job, jobs, *(itertools.repeat(x, len(jobs)) for x in run))
    else:
        results = (_extract_job(job, *run) for job in jobs)
    bar = _progress(results, len(jobs), "extract-frames")
    try:
        for n, (sample, status, error) in enumerate(bar if bar is not None else results, start=1):
            counts[status] += 1
            if error:
                print(f"error: {error}")
            if bar is None and status != "other view":
                print(f"[{n}/{len(jobs)}] {sample}: {status}")
    finally:
        if pool is not None:
            pool.shutdown()
    print("extract-frames: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return 1 if counts["failed"] else 0


def extract_frames_arguments(p: Any) -> None:
    p.add_argument("--videos", metavar="DIR", help="NTU RGB videos (<sample>_rgb.avi), searched recursively")
    p.add_argument("--skeletons", metavar="DIR", help="NTU .skeleton files, searched recursively")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/<sample>/<sample>_<id:05d>.png")
    p.add_argument("--stride", type=int, default=4, help="keep every N-th frame (default 4: 30 -> 7.5 fps)")
    p.add_argument("--views", nargs="+", default=list(FRONT_VIEWS), metavar="CcccRrrr",
                   help=f"camera+replication views to keep (default {' '.join(FRONT_VIEWS)}; 'all' keeps every view)")
    p.add_argument("--humanact12-frames", metavar="DIR", help="HumanAct12: one image folder per sample under DIR")
    p.add_argument("--fmt", choices=sorted(_FORMATS), default="png",
                   help="png (lossless, default) or jpg (quality 95: ~5x smaller, much faster to write)")
    p.add_argument("--jobs", type=int, default=1, help="samples extracted in parallel processes (default 1)")
