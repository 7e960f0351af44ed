"""Release-shaped synthetic ExPose outputs for NTU-Xpose (``motionpipe synth --scale F``, source
``expose``): one ``*_params.npz`` per person and sampled frame of every DSAG front-view sample of
the NTU-60 actions among the samples :func:`stages.synth.ntu_release.synth_ntu_release` writes.

* **Samples**: the names ``synth_ntu_release`` writes at the same ``scale`` and ``seed``
  (:func:`~stages.synth.ntu_release.chosen_samples`, its missing-skeleton names excluded: the
  ``ntu_xpose`` DAG refuses an ExPose sample without a Kinect file) whose view is one of DSAG's
  front-facing pairs (C003 R001, C002 R002; models_dsag_umcvae.md, sources.md §1.5(c)) and whose
  action is A001-A060 (NTU-60, what NTU-Xpose covers). That is about a sixth of the names.
* **Frames**: ids 0, ``STRIDE``, 2 * ``STRIDE``, ... below the sample's frame count (``STRIDE`` = 4,
  as :func:`stages.synth.xpose_dataset.synth_xpose`), every person of the Kinect file in every
  sampled frame: ``ceil(T / STRIDE) * P`` detections per sample (P = 2 for A050-A060).
* **Layout** (as ``synth_xpose``'s ``expose/`` folder and ExPose's demo, ``stages.readers.expose``):
  ``root/xpose/expose/<sample>/<stem>_<k:03d>/<stem>_<k:03d>_params.npz``, ``stem =
  <sample>_<frame:05d>``, ``k`` running over the sample in frame then detection order; in
  two-person samples the detection order swaps on ~30% of the frames (a detector's score order).
* **Consistency with the Kinect file**: the bodies come from
  :func:`~stages.synth.ntu_release.release_clip`, i.e. exactly what ``synth_ntu_release`` writes for
  the sample. ``center`` is the Kinect SpineBase colour pixel (the pixels the ``position`` pairing
  rule compares) + 2 px noise, ``transl`` + ``joints[0]`` the SpineBase in the ExPose camera frame
  (:data:`~stages.readers.expose.KINECT_TO_EXPOSE`) + 1 cm noise. Rotations are the bank motion's
  (``ntu_release.bank_motion``) at the sample's frames (axis-angle interpolated linearly for a
  slowed-down long clip): ``global_orient = KINECT_TO_EXPOSE R_y(pi) R_pelvis`` (the release's
  placement turns the motion 180 degrees about y to face the sensor), ``body_pose`` SMPL joints
  1-21, hands turning about :func:`~stages.synth.xpose_dataset.hand_axes` by smooth angles, with
  ``synth_xpose``'s noise levels; ``betas`` a constant per person + 0.05.
  In two-person samples ``synth_ntu_release`` puts the persons one behind the other on the
  optical axis, so their SpineBase pixels are often only a few pixels apart: the DAG's per-frame
  ``position`` pairing then swaps ~1% of those frames (measured at scale 0.05), as a real
  detector's boxes of overlapping people would.
* **Bytes**: every file holds ``write_detection``'s keys, dtypes and shapes in its order
  (:func:`stages.synth.expose_writer.params_arrays`: ``vertices`` zeros (10475, 3), ``joints`` the
  22 body joints), assembled directly from slices of per-sample arrays. The members that are the
  same in every file (``vertices``, ``expression``, ``jaw_pose``, the camera scalars) are
  deflated once per process. By default (``deflate=False``) the per-detection members (``fname``,
  poses, ``betas``, ``joints``, ``transl``, ``center``; ~2.3 kB of float32 noise, which deflate
  shrinks by only ~10%) are stored, not deflated: a valid npz (any zip / ``np.load`` reader, the
  repo's ExPose reader) written ~3x faster. ``deflate=True`` writes ``np.savez_compressed``'s
  bytes exactly, i.e. what :func:`~stages.synth.expose_writer.write_detection` writes for the
  same arrays (tests/test_xpose_release.py), as ExPose's demo does. The ExPose draws use their
  own generator per sample, so the ``.skeleton`` bytes of ``synth_ntu_release`` do not depend on
  this writer. Same ``scale`` and ``seed`` (and ``deflate``): same bytes.

Speed (``bench/bench_synth.py``-style timing at scale 0.05: 989 samples,
23,142 files, one process, the 2-core build machine, which other jobs were loading; the motion
bank, ~2.5 s once per process, excluded):

=================  ==========  ==============  ==============================
variant            file size   to /dev/shm     to the overlay disk (/tmp)
=================  ==========  ==============  ==============================
stored (default)   6.3 kB      ~7,800 files/s  ~4,500-5,400 files/s
                               ~49 MB/s        ~29-34 MB/s
deflate=True       5.8 kB      ~2,000-2,500/s  ~1,500-2,000 files/s
                               ~12-14 MB/s     ~9-11 MB/s
=================  ==========  ==============  ==============================

ExPose's layout is one folder and one small file per detection, so MB/s is bounded by files/s:
a stored file costs ~130 us of which a folder + a file (mkdir, open, write, close) are ~70-100
us; deflating the per-detection members (zlib level 6 on float noise, ~30 MB/s) costs ~300 us
more. The project's 50 MB/s per core is reached on tmpfs, not on this disk.
"""

from __future__ import annotations

import functools
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from stages.readers.expose import KINECT_TO_EXPOSE, PARAMS_SUFFIX
from stages.synth import ntu_release as nr
from stages.synth.expose_writer import COLOR_CAMERA, NUM_VERTICES, detection_name, image_stem
from stages.synth.xpose_dataset import (FRONT_VIEWS, KINECT_FPS, MODEL_PELVIS, SIGMA_BETAS, SIGMA_BODY,
                                        SIGMA_CENTER_PX, SIGMA_FINGER_AXIS, SIGMA_HAND, SIGMA_TRANSL, STRIDE,
                                        SWAP_FRACTION, hand_axes)

NTU60_ACTIONS = range(1, 61)
FOLDER = Path("xpose") / "expose"
_ROT_Y_PI = np.diag([-1.0, 1.0, -1.0])  # smpl_to_kinect25's turn to face the sensor
_EXPOSE_SEED_TAG = 0x45585053  # "EXPS": the ExPose draws' own stream, apart from the Kinect file's


def front_samples(scale: float, seed: int = 0, names: list[str] | None = None) -> list[tuple[int, str]]:
    """``(index, name)`` of the samples that get ExPose outputs: front views of A001-A060 among
    the names ``synth_ntu_release(root, scale, seed)`` writes (``index`` into that list; pass
    ``names``, ``chosen_samples(scale, seed)[0]``, when already known)."""
    if names is None:
        names, _missing = nr.chosen_samples(scale, seed)
    out = []
    for i, name in enumerate(names):
        camera, replication, action = int(name[5:8]), int(name[13:16]), int(name[17:20])
        if (camera, replication) in FRONT_VIEWS and action in NTU60_ACTIONS:
            out.append((i, name))
    return out


# -- rotations ------------------------------------------------------------------------------------
def _rodrigues(aa: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3, 3) matrices, float64 (series near zero)."""
    aa = np.asarray(aa, np.float64)
    t2 = np.einsum("...i,...i->...", aa, aa)
    t = np.sqrt(t2)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = np.zeros_like(x)
    K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _at(values: np.ndarray, time: np.ndarray) -> np.ndarray:
    """(P, 120, ...) bank values at fractional bank frames ``time`` (E,), linear in time."""
    i0 = np.floor(time).astype(np.int64).clip(0, values.shape[1] - 2)
    w = (time - i0).reshape((1, -1) + (1,) * (values.ndim - 2))
    return values[:, i0] * (1.0 - w) + values[:, i0 + 1] * w


def sample_detections(clip: nr.ClipSample, rng: np.random.Generator, stride: int = STRIDE) -> dict[str, np.ndarray]:
    """The ExPose tensors of one sample, (E, P, ...) float32 by Kinect body, and the detection order.

    Keys: ``frame_ids`` (E,), ``order`` (E, P) body in each detection slot, ``global_orient`` (E, P, 1, 3, 3),
    ``body_pose`` (E, P, 21, 3, 3), ``left_hand_pose`` / ``right_hand_pose`` (E, P, 15, 3, 3), ``betas``
    (E, P, 10), ``center`` (E, P, 2), ``transl`` (E, P, 3), ``joints`` (E, P, 22, 3)."""
    xyz = clip.xyz  # (T, P, 25, 3) Kinect camera space, as written
    T, P = xyz.shape[:2]
    frames_e = np.arange(0, T, stride)
    E = frames_e.size
    m = clip.motion
    time = clip.bank_time[frames_e]
    aa = np.swapaxes(_at(m.axis_angle[:P], time), 0, 1)  # (E, P, 24, 3) local rotation vectors
    world = np.swapaxes(_at(m.joints[:P].astype(np.float64), time), 0, 1)  # (E, P, 24, 3) SMPL frame
    turn = KINECT_TO_EXPOSE @ _ROT_Y_PI  # SMPL world -> ExPose camera (rotation part)
    global_orient = turn @ _rodrigues(aa[:, :, 0])  # (E, P, 3, 3)
    global_noisy = _rodrigues(rng.normal(scale=SIGMA_BODY, size=(E, P, 3))) @ global_orient
    body = _rodrigues(aa[:, :, 1:22] + rng.normal(scale=SIGMA_BODY, size=(E, P, 21, 3)))
    axes = hand_axes()
    amp = rng.uniform(0.3, 0.7, size=(1, P, 30))
    bias = rng.uniform(-0.15, 0.15, size=(1, P, 30))
    freq = rng.uniform(0.8, 1.5, size=(1, P, 30))
    phase = rng.uniform(0, 2 * np.pi, size=(1, P, 30))
    angles = amp * np.sin(2 * np.pi * freq * (frames_e / KINECT_FPS)[:, None, None] + phase) + bias  # (E, P, 30)
    noisy_axes = axes + rng.normal(scale=SIGMA_FINGER_AXIS, size=(E, P, 30, 3))
    noisy_axes /= np.linalg.norm(noisy_axes, axis=-1, keepdims=True)
    hands = _rodrigues(angles[..., None] * noisy_axes + rng.normal(scale=SIGMA_HAND, size=(E, P, 30, 3)))
    betas = rng.normal(scale=0.8, size=(1, P, 10)) + rng.normal(scale=SIGMA_BETAS, size=(E, P, 10))
    pelvis = xyz[frames_e, :, 0] @ KINECT_TO_EXPOSE.T  # (E, P, 3) SpineBase in the ExPose camera frame
    center = COLOR_CAMERA.project_expose(pelvis) + rng.normal(scale=SIGMA_CENTER_PX, size=(E, P, 2))
    transl = pelvis + rng.normal(scale=SIGMA_TRANSL, size=(E, P, 3)) - MODEL_PELVIS
    joints = (world[:, :, :22] - world[:, :, :1]) @ turn.T + MODEL_PELVIS
    order = np.tile(np.arange(P), (E, 1))
    if P == 2:
        swapped = rng.random(E) < SWAP_FRACTION
        swapped[0] = False
        order[swapped] = order[swapped][:, ::-1]
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    return {"frame_ids": frames_e, "order": order, "global_orient": f32(global_noisy[:, :, None]),
            "body_pose": f32(body), "left_hand_pose": f32(hands[:, :, :15]), "right_hand_pose": f32(hands[:, :, 15:]),
            "betas": f32(betas), "center": f32(center), "transl": f32(transl), "joints": f32(joints)}


# -- npz bytes --------------------------------------------------------------------------------------
# np.savez_compressed's zip, exactly (Python 3.11 zipfile, numpy .npy format 1.0): members opened
# with force_zip64 (a zip64 extra in the local header, versions 45), deflate at zlib's default
# level (6), dated 1980-01-01 00:00, rw------- unix attributes, no data descriptors, no comment.
_LOCAL = struct.Struct("<4s2B4HL2L2H")
_CENTRAL = struct.Struct("<4s4B4HL2L5H2L")
_END = struct.Struct("<4s4H2LH")
_ZIP64_EXTRA = struct.Struct("<HHQQ")
_OFFSET = struct.Struct("<L")
_DOSDATE = (1 << 5) | 1  # 1980-01-01
_VERSION = 45  # zip64
_CREATE_SYSTEM = 0 if os.name == "nt" else 3  # what zipfile.ZipInfo records
_ATTR = 0o600 << 16
_STORED = 0  # zipfile.ZIP_STORED

# member order of expose_writer.params_arrays (what write_detection passes to np.savez_compressed)
MEMBERS = ("fname", "betas", "expression", "global_orient", "body_pose", "left_hand_pose", "right_hand_pose",
           "jaw_pose", "vertices", "joints", "transl", "center", "focal_length_in_px", "focal_length_in_mm",
           "sensor_width", "shift_x", "shift_y")
VARIABLE_SHAPES = {"betas": (10,), "global_orient": (1, 3, 3), "body_pose": (21, 3, 3),
                   "left_hand_pose": (15, 3, 3), "right_hand_pose": (15, 3, 3), "joints": (22, 3),
                   "transl": (3,), "center": (2,)}  # float32 members that differ per detection


@functools.lru_cache(maxsize=None)
def _npy_header(descr: str, shape: tuple[int, ...]) -> bytes:
    """The ``.npy`` (1.0) header numpy writes for an array of ``descr`` and ``shape``."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _entry(key: str, raw: bytes, deflate: bool) -> tuple[bytes, bytes]:
    """(local header + member data, central-directory entry without its 4-byte offset and name)
    of member ``key.npy`` holding ``raw`` (npy header + data), as zipfile writes them."""
    name = f"{key}.npy".encode("ascii")
    method = zlib.DEFLATED if deflate else _STORED
    packed = zlib.compress(raw, 6, -15) if deflate else raw  # = zipfile's compressobj(6, DEFLATED, -15)
    crc = zlib.crc32(raw)
    local = _LOCAL.pack(b"PK\x03\x04", _VERSION, 0, 0, method, 0, _DOSDATE, crc, 0xFFFFFFFF, 0xFFFFFFFF,
                        len(name), _ZIP64_EXTRA.size) + name + _ZIP64_EXTRA.pack(1, 16, len(raw), len(packed))
    central = _CENTRAL.pack(b"PK\x01\x02", _VERSION, _CREATE_SYSTEM, _VERSION, 0, 0, method, 0, _DOSDATE, crc,
                            len(packed), len(raw), len(name), 0, 0, 0, 0, _ATTR, 0)[:-4]
    return local + packed, central



@functools.lru_cache(maxsize=None)
def _constant_entries() -> dict[str, tuple[bytes, bytes]]:
    """The members that are the same in every file (always deflated, as np.savez_compressed), made once."""
    cam = COLOR_CAMERA
    arrays = {"expression": np.zeros(10, np.float32), "jaw_pose": np.eye(3, dtype=np.float32)[None],
              "vertices": np.zeros((NUM_VERTICES, 3), np.float32),
              "focal_length_in_px": np.float32(cam.focal_px), "focal_length_in_mm": np.float32(cam.focal_mm),
              "sensor_width": np.float32(cam.sensor_width_mm), "shift_x": np.float32(0.0),
              "shift_y": np.float32(0.0)}
    out = {}
    for key, value in arrays.items():
        a = np.asarray(value)
        out[key] = _entry(key, _npy_header(a.dtype.str, a.shape) + a.tobytes(), True)
    return out


@functools.lru_cache(maxsize=None)
def _plan() -> tuple[tuple[str, bytes, tuple[bytes, bytes] | None, bytes], ...]:
    """Per member: key, ``name.npy`` bytes, the constant entry (None: per file) and the npy header."""
    const = _constant_entries()
    return tuple((key, f"{key}.npy".encode("ascii"), const.get(key),
                  _npy_header("<f4", VARIABLE_SHAPES[key]) if key in VARIABLE_SHAPES else b"")
                 for key in MEMBERS)


def detection_npz(name: str, arrays: dict[str, np.ndarray | bytes], deflate: bool = True) -> bytes:
    """The bytes of ``<name>_params.npz``: ``arrays`` holds the :data:`VARIABLE_SHAPES` members
    (float32 arrays, or their C-order bytes), ``fname`` is ``name``, the rest are the constants of
    :func:`stages.synth.expose_writer.params_arrays`. With ``deflate`` (default) the bytes are
    ``np.savez_compressed``'s (= ``write_detection``'s); without, the per-detection members are
    stored, not deflated (a valid npz that any reader opens, ~3x faster to write, ~10% larger)."""
    parts, central = [], []
    offset = 0
    for key, fname, const, header in _plan():
        if const is None:
            if key == "fname":
                f = np.array(name)
                raw = _npy_header(f.dtype.str, ()) + f.tobytes()
            else:
                value = arrays[key]
                raw = header + (value if isinstance(value, bytes) else np.asarray(value, np.float32).tobytes())
            local, entry = _entry(key, raw, deflate)
        else:
            local, entry = const
        parts.append(local)
        central += (entry, _OFFSET.pack(offset), fname)
        offset += len(local)
    directory = b"".join(central)
    n = len(MEMBERS)
    parts += (directory, _END.pack(b"PK\x05\x06", 0, 0, n, n, len(directory), offset, 0))
    return b"".join(parts)


@functools.lru_cache(maxsize=None)
def _stored_template(name_len: int) -> tuple[bytes, tuple[tuple[str, int, int, int, int, int], ...]]:
    """The stored-members file for detection names of ``name_len`` characters, with zero CRCs and
    data, and per per-file member: (key, data offset, data size, local CRC offset, central CRC
    offset, CRC of the npy header). Every size is fixed (stored members of fixed shapes), so only
    the CRCs and the data bytes change from file to file."""
    name = "0" * name_len
    zeros = {key: bytes(int(np.prod(shape)) * 4) for key, shape in VARIABLE_SHAPES.items()}
    data = detection_npz(name, zeros, deflate=False)
    slots, pos = [], 0
    central = data.rindex(b"PK\x05\x06") - sum(_CENTRAL.size + len(f"{k}.npy") for k in MEMBERS)
    for i, (key, fname, const, header) in enumerate(_plan()):
        local_size = _LOCAL.size + len(fname) + _ZIP64_EXTRA.size
        if const is None:
            if key == "fname":
                header = _npy_header(np.array(name).dtype.str, ())
                size = 4 * name_len
            else:
                size = len(zeros[key])
            slots.append((key, pos + local_size + len(header), size, pos + 14, central + 16, zlib.crc32(header)))
            pos += local_size + len(header) + size
        else:
            pos += len(const[0])
        central += _CENTRAL.size + len(fname)
    return data, tuple(slots)


_CRC = struct.Struct("<L")


def _stored_npz(name: str, arrays: dict[str, bytes]) -> bytes:
    """:func:`detection_npz` with ``deflate=False``, by filling a template (bytes identical)."""
    template, slots = _stored_template(len(name))
    out = bytearray(template)
    for key, at, size, local_crc, central_crc, header_crc in slots:
        value = name.encode("utf-32-le") if key == "fname" else arrays[key]
        out[at:at + size] = value
        crc = zlib.crc32(value, header_crc)
        _CRC.pack_into(out, local_crc, crc)
        _CRC.pack_into(out, central_crc, crc)
    return bytes(out)


def _write(path: str, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)


# -- the writer -------------------------------------------------------------------------------------
def synth_expose_release(root: Path, scale: float, seed: int = 0, *, deflate: bool = False) -> dict[str, Any]:
    """``root/xpose/expose``: the ExPose detections of the front-view NTU-60 samples that
    ``synth_ntu_release(root, scale, seed)`` writes (module docstring); ``deflate``: see
    :func:`detection_npz`. Returns a summary: ``folder``, ``samples``, ``files``, ``bytes``."""
    folder = Path(root) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    names, _missing = nr.chosen_samples(scale, seed)
    samples = files = total = 0
    for index, name in front_samples(scale, seed, names):
        clip = nr.release_clip(names, index, seed)
        det = sample_detections(clip, np.random.default_rng([seed, index, _EXPOSE_SEED_TAG]))
        P = det["order"].shape[1]
        blobs = [(key, det[key].tobytes(), det[key][0, 0].nbytes) for key in VARIABLE_SHAPES]
        sample_dir = os.path.join(folder, name)
        os.makedirs(sample_dir, exist_ok=True)
        k = 0
        for e, frame in enumerate(det["frame_ids"].tolist()):
            stem = image_stem(name, frame)
            for p in det["order"][e].tolist():
                dname = detection_name(stem, k)
                at = e * P + p
                arrays = {key: blob[at * n:(at + 1) * n] for key, blob, n in blobs}
                data = detection_npz(dname, arrays) if deflate else _stored_npz(dname, arrays)
                sub = os.path.join(sample_dir, dname)
                try:
                    os.mkdir(sub)
                except FileExistsError:
                    pass
                _write(os.path.join(sub, dname + PARAMS_SUFFIX), data)
                total += len(data)
                k += 1
        samples += 1
        files += k
    return {"folder": str(folder), "samples": samples, "files": files, "bytes": total}
