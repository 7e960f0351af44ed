"""The 52-joint Xpose layout: rest skeletons, camera frames, forward kinematics, and the DSAG and
ACTOR training layouts.

* Joints: ``dsag52`` (SMPL-X 55 without jaw and eyes, SMPL-H parents; models_dsag_umcvae.md §1.1).
* Rest skeleton per person: the SMPL-X model's ``J_regressor @ (v_template + shapedirs . betas)``
  for the person's mean betas over its detected frames (float64), jaw and eyes dropped, when an
  SMPL-X model file is configured; else our default SMPL-H 52 skeleton (``body_models``). The
  release computes one per frame; one per person is what DSAG's ``pose.py`` reads (§2.1).
* Frames: ExPose works in the OpenCV camera frame (x right in the image, y down, z forward). The
  Kinect v2 camera space of the NTU skeletons has y up, z forward and x towards the image's left
  (colorX grows as x falls; sources.md §1.2). The two differ by :data:`EXPOSE_TO_KINECT`, a half
  turn about z [I: derived from those axis conventions; the synthetic data and the pairing tests
  check it]. The root rotation is taken into Kinect space so that joints and the Kinect root
  trajectory share one frame (the release mixes the two frames).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.readers.expose import KINECT_TO_EXPOSE  # one definition of the two frames

EXPOSE_TO_KINECT = KINECT_TO_EXPOSE.T
SMPLX_DROP = (22, 23, 24)  # jaw, left eye, right eye
_KEEP_55 = tuple(j for j in range(55) if j not in SMPLX_DROP)
WRISTS = (21, 20)  # DSAG's wrist order: right, left (§2.1)


def rest_skeletons(betas: np.ndarray, present: np.ndarray, model: Any = None) -> tuple[np.ndarray, str]:
    """(P, 52, 3) rest joints from per-frame betas (F, P, B) and presence (F, P), and a provenance line."""
    from schemas.skeletons import get_skeleton
    from stages.body.models import DEFAULT_REST_PROVENANCE, default_rest_joints, rest_joints

    P = betas.shape[1]
    if model is None:
        rest = default_rest_joints("smplh52")
        assert rest.shape == (get_skeleton("dsag52").num_joints, 3)
        return np.broadcast_to(rest, (P, 52, 3)).astype(np.float64), DEFAULT_REST_PROVENANCE
    out = np.zeros((P, 52, 3))
    for p in range(P):
        rows = betas[present[:, p], p].astype(np.float64)
        mean = rows.mean(axis=0) if len(rows) else np.zeros(betas.shape[-1])
        out[p] = rest_joints(model, mean)[list(_KEEP_55)]
    return out, "SMPL-X model rest joints for each person's mean betas (jaw and eyes dropped)"


def offsets(rest: np.ndarray) -> np.ndarray:
    """(P, 52, 3) rest joints -> bone offsets on the dsag52 tree."""
    from stages.geometry.kinematics import offsets_from_joints
    from schemas.skeletons import get_skeleton

    return offsets_from_joints(rest, get_skeleton("dsag52").parents)


def expose_root_to_kinect(rotations: np.ndarray) -> np.ndarray:
    """Rotate the root (joint 0) of (..., 52, 3, 3) rotations from the ExPose into the Kinect frame."""
    out = np.array(rotations, dtype=np.float32, copy=True)
    out[..., 0, :, :] = (EXPOSE_TO_KINECT @ rotations[..., 0, :, :].astype(np.float64)).astype(np.float32)
    return out


def local_joints(rotations: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """DSAG's ``x``: FK positions (T, P, 52, 3) with the root at the rest pelvis, no translation."""
    from stages.geometry.kinematics import forward_kinematics
    from schemas.skeletons import get_skeleton

    off = offsets(rest)  # (P, 52, 3) broadcast over T
    return forward_kinematics(rotations.astype(np.float64), off[None], get_skeleton("dsag52").parents
                              ).astype(np.float32)


def dsag_arrays(rotations: np.ndarray, valid: np.ndarray, rest: np.ndarray, root: np.ndarray,
                n_real: int) -> dict[str, np.ndarray]:
    """DSAG training tensors of one sample (§2.1): ``x`` (T,2,52,3), ``pose`` (T,2,52,3,3),
    ``rot6d`` (T,2,52,6) interleaved columns, ``mean_pose`` (2,52,3), ``root`` (T,2,1,3),
    ``root_residual`` (T,6) = [person 1, person 2 - person 1], ``wrists`` (T,12) = x joints 21, 20
    of both persons, ``length_code`` (T,1), ``mask`` (T,2)."""
    from stages.geometry.rotations import SixDConvention, matrix_to_rot6d
    from stages.xpose.selection import length_code

    T = rotations.shape[0]
    x = local_joints(rotations, rest)
    x[~valid] = 0.0
    six = matrix_to_rot6d(rotations.astype(np.float64), SixDConvention.INTERLEAVED_COLUMNS)
    root = np.where(valid[..., None], root, 0.0).astype(np.float32)
    residual = np.concatenate([root[:, 0], root[:, 1] - root[:, 0]], axis=-1)
    wrists = x[:, :, list(WRISTS)].reshape(T, -1)
    return {"x": x, "pose": rotations.astype(np.float32), "rot6d": np.asarray(six.data, np.float32),
            "mean_pose": rest.astype(np.float32), "root": root[:, :, None, :], "root_residual": residual,
            "wrists": wrists.astype(np.float32), "length_code": length_code(n_real, T),
            "mask": valid.astype(bool)}


def actor_arrays(rotations: np.ndarray, valid: np.ndarray, rest: np.ndarray, root: np.ndarray,
                 n_real: int, person: int = 0) -> dict[str, np.ndarray]:
    """ACTOR layout of one person (§3.1, §4): ``poses`` (n, 52*3) axis-angle, ``joints3D`` (n, 52, 3)
    with the translation relative to frame 0, real frames only."""
    from stages.geometry.rotations import matrix_to_axis_angle

    R = rotations[:n_real, person].astype(np.float64)
    aa = matrix_to_axis_angle(R).reshape(n_real, -1)
    x = local_joints(rotations[:n_real, person:person + 1], rest[person:person + 1])[:, 0].astype(np.float64)
    trans = root[:n_real, person].astype(np.float64)
    joints = x + (trans - trans[:1])[:, None, :]
    return {"poses": aa.astype(np.float32), "joints3D": joints.astype(np.float32)}
