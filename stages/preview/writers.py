"""Preview files from RGB frame stacks: MP4 (OpenCV ``mp4v``), animated WebP (OpenCV 5's
``cv2.imencodeanimation``, lossless), animated GIF (Pillow, one global palette), and contact sheets
as PNG or EXR (RGB + ``Z`` depth) via OpenImageIO.

Why Pillow for GIF: OpenCV 5.1's GIF encoder (and OpenImageIO's) dither every frame with its own
palette, so nothing stays constant between frames: a 56-frame 320x240 preview came to 1.2 MB
(OpenCV) / 0.93 MB (OpenImageIO, 2 s), against 92 KB with one palette and no dithering. Pillow is
already pinned in requirements.lock (matplotlib needs it).

Byte stability, checked on opencv-contrib-python-headless 5.1.0 / OpenImageIO 3.2.2 / Pillow 13.0:
* GIF / WebP: the same frames and settings give the same bytes (in one process and across
  processes: tests/test_preview.py).
* MP4: FFmpeg's MOV muxer writes creation/modification times of 0 when none is set, so the same
  frames give the same file; the tests still hash the frames, not the container.
* PNG: OpenImageIO writes no time stamp.
* EXR: OpenImageIO stamps ``capDate`` with the current time unless ``DateTime`` is set, so it is
  pinned to ``FIXED_DATETIME``; compression is pinned to ``zip``.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

FIXED_DATETIME = "1970:01:01 00:00:00"  # EXR capDate: pinned, never the wall clock
FORMATS = ("mp4", "gif", "webp", "png", "exr")


def _bgr(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(frame[..., ::-1])


def encode_animation(frames: np.ndarray, fps: float, ext: str = "gif") -> bytes:
    """(T, H, W, 3) uint8 RGB -> animated GIF or WebP bytes, looping forever."""
    if ext == "gif":
        return encode_gif(frames, fps)
    if ext != "webp":
        raise ValueError(f"encode_animation: format must be gif or webp, got {ext!r}")
    import cv2

    anim = cv2.Animation()
    anim.frames = [_bgr(f) for f in frames]
    anim.durations = [_delay_ms(fps)] * len(frames)
    anim.loop_count = 0
    ok, buf = cv2.imencodeanimation(".webp", anim, [cv2.IMWRITE_WEBP_QUALITY, 101])  # > 100: lossless
    if not ok:
        raise RuntimeError(f"OpenCV could not encode an animated webp ({len(frames)} frames)")
    return buf.tobytes()


def _delay_ms(fps: float) -> int:
    return max(10, int(round(1000.0 / fps))) if fps > 0 else 50


def _palette_indices(frames: np.ndarray, colours: int = 255) -> tuple[np.ndarray, np.ndarray]:
    """One palette for every frame: median cut (Pillow) over a sample (every other pixel of up to
    8 frames), then each distinct colour of the stack mapped to its nearest palette entry (numpy,
    exact integer distances). Returns (T, H, W) uint8 indices and the (K, 3) uint8 palette."""
    from PIL import Image

    sample = np.ascontiguousarray(np.concatenate(list(frames[:: max(1, len(frames) // 8), ::2, ::2]), axis=0))
    quant = Image.fromarray(sample).quantize(colors=colours, method=Image.Quantize.MEDIANCUT,
                                             dither=Image.Dither.NONE)
    palette = np.asarray(quant.getpalette()[: 3 * colours], np.int64).reshape(-1, 3)
    rgba = np.zeros(frames.shape[:3] + (4,), np.uint8)
    rgba[..., :3] = frames
    packed = rgba.view("<u4")[..., 0]  # R | G << 8 | B << 16
    present = np.zeros(1 << 24, bool)
    present[packed.reshape(-1)] = True
    distinct = np.flatnonzero(present)
    rgb = np.stack([distinct & 255, (distinct >> 8) & 255, distinct >> 16], axis=1)
    # squared distances |c|^2 - 2 c.p + |p|^2: integers below 2^24, so exact in float32
    rgb32, pal32 = rgb.astype(np.float32), palette.astype(np.float32)
    dist = (rgb32 * rgb32).sum(1)[:, None] - 2.0 * (rgb32 @ pal32.T) + (pal32 * pal32).sum(1)[None, :]
    lut = np.zeros(1 << 24, np.uint8)
    lut[distinct] = dist.argmin(axis=1)
    return lut[packed], palette.astype(np.uint8)


def encode_gif(frames: np.ndarray, fps: float) -> bytes:
    """Animated GIF with one palette for every frame and no dithering (``_palette_indices``), written
    by Pillow: unchanged pixels stay identical from frame to frame, so each frame stores only the
    box that moved."""
    from PIL import Image

    indices, palette = _palette_indices(np.asarray(frames, np.uint8))
    flat_palette = palette.reshape(-1).tolist()
    images = []
    for idx in indices:
        im = Image.fromarray(np.ascontiguousarray(idx), mode="P")
        im.putpalette(flat_palette)
        images.append(im)
    buf = io.BytesIO()
    # optimize: each frame keeps only the palette entries it uses (smaller LZW codes; 2.9x smaller here)
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=_delay_ms(fps), loop=0,
                   optimize=True)
    return buf.getvalue()


def write_mp4(path: str | Path, frames: np.ndarray, fps: float) -> None:
    """(T, H, W, 3) uint8 RGB -> an MP4 file (MPEG-4 Part 2, fourcc ``mp4v``)."""
    import cv2

    height, width = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        raise RuntimeError(f"{path}: OpenCV could not open an mp4v video writer")
    try:
        for frame in frames:
            writer.write(_bgr(frame))
    finally:
        writer.release()


def sheet_indices(total: int, n: int) -> list[int]:
    """``n`` frame indices spread evenly over ``total`` frames, first and last included."""
    if total <= 0:
        return []
    n = max(1, min(int(n), total))
    if n == 1:
        return [0]
    return [int(i) for i in np.rint(np.linspace(0, total - 1, n)).astype(np.int64)]


def contact_sheet(images: np.ndarray, columns: int = 4, gap: int = 2, fill=0) -> np.ndarray:
    """Tile (N, H, W[, C]) images in rows of ``columns``, ``gap`` pixels apart (``fill`` between):
    (rows*H + (rows-1)*gap, cols*W + (cols-1)*gap[, C])."""
    n, h, w = images.shape[:3]
    cols = max(1, min(int(columns), n))
    rows = -(-n // cols)
    shape = (rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap) + images.shape[3:]
    sheet = np.full(shape, fill, images.dtype)
    for i in range(n):
        r, c = divmod(i, cols)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = images[i]
    return sheet


def _write_oiio(path: str | Path, pixels: np.ndarray, channel_names: tuple[str, ...], pixel_type: str,
                attributes: dict[str, object]) -> None:
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise RuntimeError(f"{path}: OpenImageIO has no writer for this format ({oiio.geterror()})")
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], pixel_type)
    spec.channelnames = channel_names
    for key, value in attributes.items():
        spec.attribute(key, value)
    if not (out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels)) and out.close()):
        raise RuntimeError(f"{path}: OpenImageIO could not write it ({out.geterror()})")


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    """(H, W, 3) uint8 RGB -> PNG (OpenImageIO)."""
    _write_oiio(path, rgb, ("R", "G", "B"), "uint8", {})


def write_exr(path: str | Path, rgb: np.ndarray, depth: np.ndarray) -> None:
    """(H, W, 3) uint8 RGB + (H, W) float depth -> EXR with float R, G, B (0..1) and ``Z``."""
    pixels = np.concatenate([rgb.astype(np.float32) / np.float32(255.0),
                             np.asarray(depth, np.float32)[..., None]], axis=-1)
    _write_oiio(path, pixels, ("R", "G", "B", "Z"), "float", {"compression": "zip", "DateTime": FIXED_DATETIME})


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 RGB image (written to a private temp file and read back:
    OpenImageIO's Python binding writes files only)."""
    with tempfile.TemporaryDirectory(prefix="motionpipe-preview-") as tmp:
        path = os.path.join(tmp, "sheet.png")
        write_png(path, rgb)
        return Path(path).read_bytes()
