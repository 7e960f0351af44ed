"""A fixed camera for a whole clip, chosen from the clip's extent in the canonical frame.

Joints are first put in the canonical frame (right-handed, y up, metres) with the record's own
``frame.to_canonical`` transform (``schemas.clip.FRAMES``): HumanML3D's y-up frames, AMASS's and
Human3.6M's z-up worlds and the Kinect camera frame all end up y up. The camera then looks at the
centre of the clip's bounding box (every frame, every actor) from a fixed direction, far enough for
the whole box to fit: a pinhole look-at (default) or an orthographic view.

* Kinect camera frame (NTU): the sensor looks along +z, so the default view comes from the sensor's
  side (the performers face it).
* Every other frame: SMPL's rest pose faces +z (``schemas.skeletons`` ``_Y_UP_REST``), so the
  camera sits on the +z side looking back at the body's front.

Both are turned by ``azimuth`` about y and raised by ``elevation``, so the floor grid is visible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NEAR = 0.05  # metres: points closer to the camera than this are not drawn


@dataclass(frozen=True)
class Camera:
    """Look-at camera: pinhole with vertical field of view ``fov_y`` (degrees), or orthographic
    when ``ortho_height`` (metres of world shown vertically) is above 0."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    width: int
    height: int
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_y: float = 40.0
    ortho_height: float = 0.0

    def basis(self) -> np.ndarray:
        """(3, 3) rows: image right, image up, viewing direction (world frame, float64)."""
        forward = np.subtract(self.target, self.eye, dtype=np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, np.float64))
        norm = np.linalg.norm(right)
        if norm < 1e-9:  # looking straight along ``up``: any right vector will do
            right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
            norm = np.linalg.norm(right)
        right /= norm
        return np.stack([right, np.cross(right, forward), forward])

    @property
    def focal(self) -> float:
        """Pixels per unit of x/z (pinhole) or per metre (orthographic)."""
        if self.ortho_height > 0:
            return self.height / self.ortho_height
        return (self.height / 2.0) / math.tan(math.radians(self.fov_y) / 2.0)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (..., 3) -> pixel coordinates (..., 2) (x right, y down) and depth (...)
        along the viewing direction, both float64. Points behind the camera get depth <= 0."""
        cam = (np.asarray(points, np.float64) - np.asarray(self.eye, np.float64)) @ self.basis().T
        depth = cam[..., 2]
        if self.ortho_height > 0:
            scale = np.full_like(depth, self.focal)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = self.focal / np.where(depth > NEAR, depth, np.nan)
        uv = np.stack([self.width / 2.0 + cam[..., 0] * scale, self.height / 2.0 - cam[..., 1] * scale], axis=-1)
        return uv, depth


def to_canonical(joints: np.ndarray, to_canonical_4x4) -> np.ndarray:
    """Apply a record's 4x4 ``frame.to_canonical`` transform to points (..., 3) (float64 out)."""
    m = np.asarray(to_canonical_4x4, np.float64)
    return np.asarray(joints, np.float64) @ m[:3, :3].T + m[:3, 3]


def fit_camera(points: np.ndarray, width: int, height: int, *, frame_tag: str = "canonical",
               kind: str = "pinhole", fov_y: float = 40.0, azimuth: float = 25.0, elevation: float = 15.0,
               margin: float = 1.1) -> Camera:
    """The camera that shows every finite point of ``points`` (..., 3), canonical frame."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 2.0, 1.0])
    else:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2.0
    forward = np.array([0.0, 0.0, 1.0]) if frame_tag == "kinect_camera" else np.array([0.0, 0.0, -1.0])
    az, el = math.radians(azimuth), math.radians(elevation)
    rot_y = np.array([[math.cos(az), 0.0, math.sin(az)], [0.0, 1.0, 0.0], [-math.sin(az), 0.0, math.cos(az)]])
    forward = rot_y @ forward
    forward = np.array([forward[0] * math.cos(el), -math.sin(el), forward[2] * math.cos(el)])
    basis = Camera((0.0, 0.0, 0.0), tuple(forward.tolist()), width, height).basis()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    local = (corners - center) @ basis.T  # the box corners in camera axes, centred on the target
    half_w = np.maximum(np.abs(local[:, 0]).max(), 0.3)
    half_h = np.maximum(np.abs(local[:, 1]).max(), 0.3)
    aspect = width / height
    if kind == "ortho":
        view_h = 2.0 * margin * max(half_h, half_w / aspect)
        eye = center - forward * (float(np.abs(local[:, 2]).max()) + 1.0)
        return Camera(tuple(eye.tolist()), tuple(center.tolist()), width, height, ortho_height=view_h)
    if kind != "pinhole":
        raise ValueError(f"camera kind must be 'pinhole' or 'ortho', got {kind!r}")
    tan_v = math.tan(math.radians(fov_y) / 2.0)
    tan_h = tan_v * aspect
    # each corner inside the frustum: |x| <= tan_h * (z + d) and |y| <= tan_v * (z + d)
    need = np.maximum(margin * np.abs(local[:, 0]) / tan_h, margin * np.abs(local[:, 1]) / tan_v) - local[:, 2]
    dist = max(float(need.max()), 0.5 - float(local[:, 2].min()))  # and every corner in front
    eye = center - forward * dist
    return Camera(tuple(eye.tolist()), tuple(center.tolist()), width, height, fov_y=fov_y)
