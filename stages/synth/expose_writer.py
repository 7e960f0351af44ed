"""Writers of ExPose's native outputs and of the matching colour video, from given arrays.

* ``write_detection``: one ``<stem>_<k:03d>/<stem>_<k:03d>_params.npz`` as ExPose's demo writes it
  with ``--save-params True`` ([S] "vchoutas/expose demo.py, save_params branch"): ``fname``, the
  final-stage tensors (rotation matrices, float32) and the camera keys. ``vertices`` is written with
  ExPose's shape (10475, 3) but as zeros (the mesh is not modelled); ``joints`` holds the 22 SMPL-X
  body joints only (ExPose writes every model joint; row 0, the pelvis, is what readers use).
* ``write_dsag_h5``: the DSAG-style h5 chunk (models_dsag_umcvae.md §1.1), 2 person slots per row,
  absent slots all zero, ``track_times=False`` so equal input gives equal bytes.
* ``write_video``: an MJPG ``.avi`` (NTU's ``<sample>_rgb.avi`` naming is the caller's), each person
  drawn as filled circles at its projected joints.

Bytes are deterministic: ``np.savez_compressed`` stamps every member 1980-01-01 (Python 3.11's
``ZipFile.open(name, "w")`` uses ``ZipInfo``'s default date), HDF5 object times are off, and
OpenCV's MJPG encoder is deterministic for equal frames (all checked by tests/test_xpose_synth.py).

:data:`COLOR_CAMERA` is the one place for the synthetic colour camera (a pinhole for NTU's
1920x1080 Kinect v2 colour image; the focal length is our choice, not a calibration).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.readers.expose import MAX_PERSONS, PARAMS_SUFFIX

NUM_VERTICES = 10475  # SMPL-X mesh size, the shape ExPose writes ``vertices`` with


@dataclass(frozen=True)
class ColorCamera:
    """A pinhole colour camera at the Kinect's origin (synthetic constants, sources.md §1.2 sizes)."""

    width: int = 1920
    height: int = 1080
    focal_px: float = 1060.0
    cx: float = 960.0
    cy: float = 540.0
    sensor_width_mm: float = 36.0  # only used to state focal_length_in_mm

    def project_expose(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) points in the ExPose/OpenCV camera frame (x right, y down) -> (..., 2) pixels."""
        xyz = np.asarray(xyz, np.float64)
        return np.stack([self.cx + self.focal_px * xyz[..., 0] / xyz[..., 2],
                         self.cy + self.focal_px * xyz[..., 1] / xyz[..., 2]], axis=-1)

    def project_kinect(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) Kinect camera-space points (x to the sensor's left, y up) -> (..., 2) pixels."""
        xyz = np.asarray(xyz, np.float64)
        return self.project_expose(np.stack([-xyz[..., 0], -xyz[..., 1], xyz[..., 2]], axis=-1))

    @property
    def focal_mm(self) -> float:
        return self.focal_px * self.sensor_width_mm / self.width

    def as_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "focal_px": self.focal_px, "cx": self.cx,
                "cy": self.cy, "sensor_width_mm": self.sensor_width_mm}


COLOR_CAMERA = ColorCamera()
VIDEO_SCALE = 0.25  # rgb/*.avi are 480x270: colour pixels * VIDEO_SCALE
VIDEO_FPS = 30.0
PERSON_COLOURS_BGR = ((0, 0, 255), (0, 255, 0), (255, 0, 0))  # person 0 red, 1 green, others blue


def image_stem(sample: str, frame_id: int) -> str:
    """Our frame-extraction naming: ``<sample>_<frame id:05d>`` (image ``<stem>.png``)."""
    return f"{sample}_{int(frame_id):05d}"


def detection_name(stem: str, k: int) -> str:
    """ExPose's per-detection name ``<stem>_<k:03d>`` (k: running index over the folder)."""
    return f"{stem}_{int(k):03d}"


def params_arrays(name: str, global_orient: np.ndarray, body_pose: np.ndarray, left_hand_pose: np.ndarray,
                  right_hand_pose: np.ndarray, betas: np.ndarray, center: np.ndarray, transl: np.ndarray,
                  joints: np.ndarray, camera: ColorCamera = COLOR_CAMERA) -> dict[str, np.ndarray]:
    """The arrays of one ``*_params.npz``, in ExPose's shapes and dtypes (float32, ``fname`` 0-d str)."""
    f32 = lambda a, shape: np.asarray(a, np.float32).reshape(shape)  # noqa: E731
    return {"fname": np.array(name),
            "betas": f32(betas, (10,)), "expression": np.zeros(10, np.float32),
            "global_orient": f32(global_orient, (1, 3, 3)), "body_pose": f32(body_pose, (21, 3, 3)),
            "left_hand_pose": f32(left_hand_pose, (15, 3, 3)), "right_hand_pose": f32(right_hand_pose, (15, 3, 3)),
            "jaw_pose": np.eye(3, dtype=np.float32)[None], "vertices": np.zeros((NUM_VERTICES, 3), np.float32),
            "joints": np.asarray(joints, np.float32), "transl": f32(transl, (3,)), "center": f32(center, (2,)),
            "focal_length_in_px": np.float32(camera.focal_px), "focal_length_in_mm": np.float32(camera.focal_mm),
            "sensor_width": np.float32(camera.sensor_width_mm), "shift_x": np.float32(0.0),
            "shift_y": np.float32(0.0)}


def write_detection(folder: str | os.PathLike, stem: str, k: int, arrays: dict[str, np.ndarray]) -> str:
    """Write ``folder/<stem>_<k>/<stem>_<k>_params.npz``; ``arrays`` from :func:`params_arrays` (its
    ``fname`` is replaced by the detection name). Returns the path relative to ``folder``."""
    name = detection_name(stem, k)
    rel = f"{name}/{name}{PARAMS_SUFFIX}"
    os.makedirs(os.path.join(folder, name), exist_ok=True)
    np.savez_compressed(os.path.join(folder, rel), **{**arrays, "fname": np.array(name)})
    return rel


def write_dsag_h5(path: str | os.PathLike, file_names: list[str], global_orient: np.ndarray, body_pose: np.ndarray,
                  left_hand_pose: np.ndarray, right_hand_pose: np.ndarray, betas: np.ndarray) -> None:
    """A DSAG-style ExPose h5: ``global_orient`` (F,2,3,3), ``body_pose`` (F,2,21,3,3), hands
    (F,2,15,3,3), ``betas`` (F,2,10) float32 and ``file_names`` (F,) fixed-length byte strings."""
    import h5py

    rows = len(file_names)
    shapes = {"global_orient": (3, 3), "body_pose": (21, 3, 3), "left_hand_pose": (15, 3, 3),
              "right_hand_pose": (15, 3, 3), "betas": (10,)}
    data = {"global_orient": global_orient, "body_pose": body_pose, "left_hand_pose": left_hand_pose,
            "right_hand_pose": right_hand_pose, "betas": betas}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w", libver="earliest") as f:
        for key, tail in shapes.items():
            arr = np.asarray(data[key], np.float32).reshape((rows, MAX_PERSONS) + tail)
            f.create_dataset(key, data=arr, track_times=False)
        names = np.array([n.encode("ascii") for n in file_names], dtype=f"S{max([len(n) for n in file_names] + [1])}")
        f.create_dataset("file_names", data=names, track_times=False)


def write_video(path: str | os.PathLike, points_px: np.ndarray, *, scale: float = VIDEO_SCALE,
                camera: ColorCamera = COLOR_CAMERA, fps: float = VIDEO_FPS, radius: int = 3) -> tuple[int, int]:
    """An MJPG ``.avi`` of ``points_px`` (T, P, J, 2) colour-image pixels (NaN: not drawn), drawn at
    ``scale`` as filled circles, person ``p`` in ``PERSON_COLOURS_BGR[p]``, joint 0 twice as large.
    Returns the video size (width, height)."""
    import cv2

    size = (int(round(camera.width * scale)), int(round(camera.height * scale)))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(os.fspath(path), cv2.VideoWriter_fourcc(*"MJPG"), float(fps), size)
    if not writer.isOpened():
        raise RuntimeError(f"{path}: OpenCV cannot open an MJPG video writer")
    pts = np.asarray(points_px, np.float64) * scale
    try:
        for frame in pts:
            img = np.zeros((size[1], size[0], 3), np.uint8)
            for p, person in enumerate(frame):
                colour = PERSON_COLOURS_BGR[min(p, len(PERSON_COLOURS_BGR) - 1)]
                for j, (u, v) in enumerate(person):
                    if np.isfinite(u) and np.isfinite(v):
                        cv2.circle(img, (int(round(u)), int(round(v))), radius * (2 if j == 0 else 1), colour, -1)
            writer.write(img)
    finally:
        writer.release()
    return size
