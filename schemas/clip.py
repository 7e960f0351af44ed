"""The canonical clip record every reader produces (schema ``clip``, versioned).

A record is lossless with respect to its source: every source frame at the source rate, the
source's own joint set and label space. Resampling, joint-set mapping, cropping and axis
normalisation are separate stages.

Arrays (P actors, T frames, J joints):

* ``joints``    (P, T, J, 3) float32, metres, in the frame named by ``frame``
* ``valid``     (P, T) bool: the actor is present and its joints are finite in that frame
* ``rotations`` (P, T, J, 3, 3) float32, optional: local joint rotations as matrices, on the
  clip's skeleton or, when ``rotation_skeleton`` is set, on that one (UESTC ships SPIN-49 joints
  and SMPL-24 rotations)
* ``root``      (P, T, 3) float32, optional: root translation in metres
* ``channels``  extra source channels: per joint (P, T, J, k), e.g. NTU ``depth_xy``, or per
  frame (P, T, k), e.g. AMASS ``dmpls``

Metadata (JSON): ``clip_id`` (stable, from the source's own naming), ``source``,
``source_meta`` (subject, camera, setup, replication, view, ...), ``fps``, ``skeleton``,
``labels`` (``{"space", "id", "name"}`` in the source's label space; coarse and fine where the
source has both), ``captions`` (``{"text", "start", "end"}``, seconds), ``provenance``
(``path`` relative to the source root, file ``digest``, ``frame_range``, ``notes``) and
``frame``: the coordinate frame's tag plus the 4x4 transform to the canonical world frame
(right-handed, y up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import SchemaError
from pipeline.schema import Array, Json, Schema

SCHEMA_NAME = "clip"
SCHEMA_VERSION = "1"
IDENTITY = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]

# Coordinate frames readers report, with their transform to the canonical frame (y up, metres).
FRAMES: dict[str, list[list[float]]] = {
    "canonical": IDENTITY,
    # Kinect v2 camera space: x to the sensor's left, y up, z out of the sensor, metres.
    "kinect_camera": IDENTITY,
    # z-up worlds (AMASS, Human3.6M): a -90 degree rotation about x makes y up.
    "z_up": [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
    # HumanML3D's pose_data: z-up (x, y, z) stored as (x, z, y), a reflection of the canonical frame.
    "humanml3d_pose_data": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
    # HumanML3D's joints/ (pose_data with x negated): the canonical frame turned 180 degrees about y.
    "humanml3d": [[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
}


@dataclass
class ClipRecord:
    """One clip, as read from its source (see the module docstring for every field)."""

    clip_id: str
    source: str
    fps: float
    skeleton: str
    joints: np.ndarray
    valid: np.ndarray
    frame: str = "canonical"
    source_meta: dict[str, Any] = field(default_factory=dict)
    labels: list[dict[str, Any]] = field(default_factory=list)
    captions: list[dict[str, Any]] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)
    rotations: np.ndarray | None = None
    root: np.ndarray | None = None
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    rotation_skeleton: str | None = None  # None: the rotations are on ``skeleton``

    @property
    def actors(self) -> int:
        return int(self.joints.shape[0])

    @property
    def frames(self) -> int:
        return int(self.joints.shape[1])

    def validate(self) -> "ClipRecord":
        """Raise ``SchemaError`` naming the field when a shape, dtype or value is wrong."""
        CLIP_SCHEMA.validate(self.to_record())
        if self.frame not in FRAMES:
            raise SchemaError(f"clip.frame: unknown frame {self.frame!r} (known: {', '.join(FRAMES)})")
        if not (isinstance(self.fps, (int, float)) and self.fps > 0):
            raise SchemaError(f"clip.fps: must be a positive number, got {self.fps!r}")
        if self.rotations is not None:
            want = self.joints.shape[2]
            if self.rotation_skeleton is not None:
                from schemas.skeletons import get_skeleton

                want = get_skeleton(self.rotation_skeleton).num_joints
            if self.rotations.shape[:3] != (*self.joints.shape[:2], want):
                raise SchemaError(f"clip.rotations: expected (P, T, {want}, 3, 3) for skeleton "
                                  f"{self.rotation_skeleton or self.skeleton}, got {self.rotations.shape}")
        for name, arr in self.channels.items():
            per_joint = arr.ndim == 4 and arr.shape[:3] == self.joints.shape[:3]
            per_frame = arr.ndim == 3 and arr.shape[:2] == self.joints.shape[:2]
            if not (per_joint or per_frame):
                raise SchemaError(f"clip.channels.{name}: expected (P, T, J, k) or (P, T, k) with P, T, J = "
                                  f"{self.joints.shape[:3]}, got {arr.shape}")
        for i, label in enumerate(self.labels):
            if set(label) != {"space", "id", "name"}:
                raise SchemaError(f"clip.labels[{i}]: expected keys space, id, name, got {sorted(label)}")
        for i, cap in enumerate(self.captions):
            if set(cap) != {"text", "start", "end"}:
                raise SchemaError(f"clip.captions[{i}]: expected keys text, start, end, got {sorted(cap)}")
        return self

    # -- engine encoding (a record of arrays + JSON, see pipeline.codec) --------------------
    def metadata(self) -> dict[str, Any]:
        return {"clip_id": self.clip_id, "source": self.source, "fps": float(self.fps), "skeleton": self.skeleton,
                "frame": {"tag": self.frame, "to_canonical": FRAMES.get(self.frame, IDENTITY)},
                "source_meta": self.source_meta, "labels": self.labels, "captions": self.captions,
                "provenance": self.provenance, "rotation_skeleton": self.rotation_skeleton,
                "schema": [SCHEMA_NAME, SCHEMA_VERSION]}

    def to_record(self) -> dict[str, Any]:
        record: dict[str, Any] = {"joints": self.joints, "valid": self.valid, "meta": self.metadata()}
        if self.rotations is not None:
            record["rotations"] = self.rotations
        if self.root is not None:
            record["root"] = self.root
        for name, arr in sorted(self.channels.items()):
            record[f"channel_{name}"] = arr
        return record

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> "ClipRecord":
        meta = record["meta"]
        channels = {k[len("channel_"):]: v for k, v in record.items() if k.startswith("channel_")}
        return cls(clip_id=meta["clip_id"], source=meta["source"], fps=meta["fps"], skeleton=meta["skeleton"],
                   joints=record["joints"], valid=record["valid"], frame=meta["frame"]["tag"],
                   source_meta=meta["source_meta"], labels=meta["labels"], captions=meta["captions"],
                   provenance=meta["provenance"], rotations=record.get("rotations"), root=record.get("root"),
                   channels=channels, rotation_skeleton=meta.get("rotation_skeleton"))


class _ClipSchema(Schema):
    """``Schema`` of ``ClipRecord.to_record()``: fixed fields plus any ``channel_*`` arrays."""

    def validate(self, value: Any) -> None:
        if not isinstance(value, dict):
            raise SchemaError(f"{self.name}: expected a record (dict), got {type(value).__name__}")
        fixed = {k: v for k, v in value.items() if not k.startswith("channel_")}
        super().validate(fixed)
        for key, arr in value.items():
            if key.startswith("channel_") and not isinstance(arr, np.ndarray):
                raise SchemaError(f"{self.name}.{key}: expected an ndarray, got {type(arr).__name__}")


CLIP_SCHEMA = _ClipSchema(
    name=SCHEMA_NAME, version=SCHEMA_VERSION,
    fields={"joints": Array("float32", ("P", "T", "J", 3)), "valid": Array("bool", ("P", "T")),
            "rotations": Array("float32", ("P", "T", None, 3, 3)), "root": Array("float32", ("P", "T", 3)),
            "meta": Json()},
    optional=frozenset({"rotations", "root"}))


def write_npz(record: ClipRecord, path: str, joint_names: list[str]) -> None:
    """``motionpipe convert`` output: ``joints``, ``valid``, ``fps``, ``joint_names``, optional
    ``rotations``/``root``/channels, and ``metadata`` (the JSON text). No pickle needed to read."""
    import json

    arrays = {k: v for k, v in record.to_record().items() if k != "meta"}
    arrays.update(fps=np.asarray(record.fps, dtype=np.float64), joint_names=np.asarray(joint_names, dtype=np.str_),
                  metadata=np.asarray(json.dumps(record.metadata(), sort_keys=True)))
    np.savez(path, **arrays)
