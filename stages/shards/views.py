"""Dataset views: which tensors of which clips go into a training shard set, per split.

A view's ``build`` function turns one clip's upstream records into a sample, ``(split,
{tensor: array}, meta)``, or ``None`` to leave the clip out. The tensors a view declares are the
members of every sample (``<key>.<tensor>.npy``); ``meta`` becomes ``<key>.json``. Views are
declared in ``dags/views.py`` and turned into stages by ``stages/steps/shards.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

UNSPLIT = "unsplit"  # clips whose source gives no split


@dataclass(frozen=True)
class View:
    name: str
    version: str
    description: str
    inputs: dict[str, str]  # port -> upstream stage (the first port defines the clips)
    build: Callable[..., tuple[str, dict[str, np.ndarray], dict[str, Any]] | None]
    tensors: dict[str, tuple[str, tuple[int | None, ...]]]  # name -> (dtype, shape; None = variable)
    optional: frozenset[str] = frozenset()  # ports that may lack a clip (all optional: the union)
    stats: dict[str, tuple[str, str]] = field(default_factory=dict)  # name -> (global stage, field)
    windowing: dict[str, int] = field(default_factory=dict)  # the models' defaults: window, unit_length

    def descriptor(self) -> dict[str, Any]:
        """The ``dataset`` entry of ``shards.json``."""
        return {"view": self.name, "version": self.version, "description": self.description,
                "tensors": {k: {"dtype": d, "shape": list(s)} for k, (d, s) in sorted(self.tensors.items())},
                "windowing": dict(sorted(self.windowing.items()))}


def _clip_meta(record: dict) -> dict[str, Any]:
    return record["meta"]


# -- hml263: T2M-GPT / MDM (HumanML3D 263 features + joints + captions) ----------------------------

def hml263_sample(features: dict, joints: dict) -> tuple[str, dict, dict] | None:
    """``hml_features`` + ``humanml3d_joints`` (captions, split) of one HumanML3D clip."""
    meta = _clip_meta(joints)
    source = meta["source_meta"]
    motion = features["features"]
    sample_meta = {"clip_id": meta["clip_id"], "length": int(motion.shape[0]), "fps": float(features["meta"]["fps"]),
                   "captions": meta["captions"], "tokens": source.get("tokens", []), "labels": meta["labels"],
                   "source": source.get("dataset", meta["source"]), "split": source.get("split") or UNSPLIT,
                   "provenance": {"source_clip": source.get("source_clip"), "features": features["meta"].get("mode"),
                                  "index_line": source.get("index_line")}}
    return sample_meta["split"], {"motion": motion, "joints": features["joints"]}, sample_meta


# -- actor: UM-CVAE / ACTOR (rotations in PyTorch3D row 6D, translation, joints, label) -----------

def actor_sample(humanact12: dict | None, uestc: dict | None) -> tuple[str, dict, dict] | None:
    """One ACTOR-release clip (HumanAct12Poses or UESTC): SMPL rotations as row-6D (the ACTOR /
    PyTorch3D convention), axis-angle ``poses`` (T, 72), root translation relative to frame 0,
    joints, and the action label ``y``."""
    from schemas.clip import ClipRecord
    from stages.geometry.rotations import SixDConvention, matrix_to_axis_angle, matrix_to_rot6d

    record = ClipRecord.from_record(humanact12 if humanact12 is not None else uestc)
    R = record.rotations[0].astype(np.float64)  # (T, 24, 3, 3)
    T = R.shape[0]
    six = np.asarray(matrix_to_rot6d(R, SixDConvention.ROWS).data, np.float32)
    poses = matrix_to_axis_angle(R).reshape(T, -1).astype(np.float32)
    root = record.root[0] if record.root is not None else record.joints[0, :, 0]
    trans = (root - root[:1]).astype(np.float32)
    label = record.labels[0]
    split = record.source_meta.get("split") or ("train" if humanact12 is not None else UNSPLIT)
    meta = {"clip_id": record.clip_id, "length": T, "fps": float(record.fps), "y": int(label["id"]),
            "labels": record.labels, "label_space": label["space"], "source": record.source, "split": split,
            "rot6d": "rows (PyTorch3D matrix_to_rotation_6d; ACTOR, UM-CVAE)", "translation": "relative to frame 0",
            "provenance": record.provenance}
    return split, {"rot6d": six, "poses": poses, "translation": trans,
                   "joints3d": record.joints[0].astype(np.float32)}, meta


def actor_humanact12_sample(humanact12: dict) -> tuple[str, dict, dict] | None:
    """The ``actor`` view of HumanAct12Poses clips only (one UM-CVAE dataset)."""
    return actor_sample(humanact12, None)


def actor_uestc_sample(uestc: dict) -> tuple[str, dict, dict] | None:
    """The ``actor`` view of UESTC clips only."""
    return actor_sample(None, uestc)


BABEL_FPS = 30.0  # ACTOR-style BABEL clips at 30 fps [I: the UM-CVAE BABEL loader was not read]


def actor_babel_sample(segment: dict) -> tuple[str, dict, dict] | None:
    """A BABEL segment clip (``babel_segments``; BABEL-60 with ``[params.babel_segments] subset =
    "babel60"``) in the ACTOR representation: the 22 SMPL+H body rotations plus identity rows for
    SMPL's two hand joints (22, 23) [I], resampled to 30 fps by a whole-frame step, translation from
    frame 0 in the AMASS z-up world, label ``y`` = the segment's BABEL class id."""
    from schemas.clip import ClipRecord
    from stages.geometry.rotations import SixDConvention, matrix_to_axis_angle, matrix_to_rot6d

    record = ClipRecord.from_record(segment)
    label = next((lab for lab in record.labels if lab["space"].startswith("babel")), None)
    if label is None or record.rotations is None:
        return None
    step = max(1, int(round(float(record.fps) / BABEL_FPS)))
    body = record.rotations[0, ::step, :22].astype(np.float64)
    R = np.concatenate([body, np.broadcast_to(np.eye(3), (body.shape[0], 2, 3, 3))], axis=1)
    T = R.shape[0]
    root = (record.root[0] if record.root is not None else record.joints[0, :, 0])[::step]
    babel = record.source_meta.get("babel", {})
    split = "val" if "val" in str(babel.get("file", "")) else "train"
    meta = {"clip_id": record.clip_id, "length": T, "fps": float(record.fps) / step, "y": int(label["id"]),
            "labels": record.labels, "label_space": label["space"], "source": record.source, "split": split,
            "rot6d": "rows (PyTorch3D matrix_to_rotation_6d; ACTOR, UM-CVAE)", "translation": "relative to frame 0",
            "frame": record.frame, "captions": [{"text": babel.get("raw_label", ""), "start": 0.0, "end": 0.0}],
            "provenance": record.provenance}
    return split, {"rot6d": np.asarray(matrix_to_rot6d(R, SixDConvention.ROWS).data, np.float32),
                   "poses": matrix_to_axis_angle(R).reshape(T, -1).astype(np.float32),
                   "translation": (root - root[:1]).astype(np.float32),
                   "joints3d": record.joints[0, ::step, :22].astype(np.float32)}, meta


# -- dsag: DSAG (52 joints, interleaved-column 6D, root residual, wrists, length code) ------------

def dsag_sample(dsag: dict) -> tuple[str, dict, dict] | None:
    """One ``*_xpose_dsag`` sample as DSAG's ``pose.py`` consumes it."""
    meta = dsag["meta"]
    tensors = {k: dsag[k] for k in ("x", "rot6d", "mean_pose", "root_residual", "wrists", "length_code", "mask")}
    sample_meta = {"clip_id": meta["sample"], "length": int(meta["frames"]), "window": int(meta["length"]),
                   "y": int(meta["label"]), "label_space": meta["label_space"], "split": meta["split"],
                   "source": meta["dataset"], "rot6d": "interleaved_columns (DSAG rotmat_to_rot6d)",
                   "frame": meta["frame"], "provenance": {"sources": meta.get("sources", []), "rest": meta.get("rest")}}
    if "action" in meta:
        sample_meta["action"] = int(meta["action"])  # the NTU class id (1-based)
    if meta.get("labels"):
        sample_meta["labels"] = meta["labels"]
    return meta["split"], tensors, sample_meta
