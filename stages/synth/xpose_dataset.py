"""Synthetic inputs of the ExPose refinement (NTU-Xpose, HumanAct12-Xpose) from known motion.

``synth_xpose(root, n_clips, seed, stride=4, quirks=False)`` writes, in the native formats:

* ``ntu/<sample>.skeleton``: Kinect v2 files (``stages.synth.ntu_writer``), 40-80 frames at 30 fps,
  colour pixels projected with :data:`~stages.synth.expose_writer.COLOR_CAMERA`; front-facing views
  (C003 R001, C002 R002, kept by DSAG) and other views; single-person classes and A058
  (shaking hands, two persons);
* ``expose/<sample>/<stem>_<k:03d>/<stem>_<k:03d>_params.npz``: one ExPose detection per person
  for frames 0, stride, 2 * stride, ... (``stem = <sample>_<frame:05d>``);
* ``expose_h5/chunk_000.h5``: the same detections as a DSAG-style h5 (2 slots in detection order,
  rows of all samples shuffled); with quirks, the NaN-pose sample's rows are alone in
  ``chunk_001.h5`` so that the error it raises does not hide the other samples;
* ``rgb/<sample>_rgb.avi``: 480x270 MJPG videos (colour pixels x ``VIDEO_SCALE`` = 0.25), persons
  drawn as filled circles at their projected Kinect joints (person 0 red, person 1 green);
* ``humanact12/*.npy`` raw HumanAct12 clips (``humanact12_writer``) and single-person ExPose
  outputs under ``expose_humanact12/<clip>/`` (stems ``<clip>_<frame:05d>``). The real
  HumanAct12 frames are PHSPD camera-2 images (sources.md §2.1); no public code makes
  HumanAct12-Xpose (models_dsag_umcvae.md §0), so this layout is our assumption;
* ``truth/xpose_truth.npz``: what the tests compare against (clean rotations, hand axes, person
  order per frame, the quirks; see :func:`synth_xpose`).

Geometry: motion (``stages.synth.motion``, SMPL frame: y up, facing +z) is turned about y by the
view's yaw and placed ``DISTANCE`` m in front of the sensor: ``p_K = R_y(yaw) p_W + t`` in Kinect
camera space. The ExPose camera frame is ``p_E = KINECT_TO_EXPOSE p_K`` (diag(-1, -1, 1)), so the
written ``global_orient`` is ``KINECT_TO_EXPOSE R_y(yaw) R_pelvis``; for a person facing the camera
(yaw = pi) that is diag(1, -1, -1) R_pelvis, the 180 degree turn about x that DSAG's
``files/camera.npy`` holds (models_dsag_umcvae.md §1.2). Local rotations do not depend on the frame:
``body_pose`` = SMPL-24 joints 1-21 (= SMPL-X body joints 1-21). Each of the 30 hand joints turns
about its own fixed axis (:func:`hand_axes`, the same for every clip and seed) by a smooth angle
that takes both signs. Noise: axis-angle jitter sigma 0.05 rad (global and body) and 0.08 rad
(hands), finger-axis noise 0.03, betas = a constant per person + 0.05, ``center`` = projected
pelvis + 2 px, ``transl`` + 0.01 m. In two-person samples the detection order swaps on ~30% of the
frames, as a detector's score order does.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo

STRIDE = 4
KINECT_FPS = 30.0
SENSOR_HEIGHT = 0.9  # metres: Kinect y = world y - SENSOR_HEIGHT
DISTANCE = 3.5  # metres from the sensor to the clip's mean pelvis position
SIGMA_BODY, SIGMA_HAND, SIGMA_FINGER_AXIS = 0.05, 0.08, 0.03  # radians / axis units
SIGMA_BETAS, SIGMA_CENTER_PX, SIGMA_TRANSL = 0.05, 2.0, 0.01
SWAP_FRACTION = 0.3
HAND_AXIS_SEED = 52  # hand_axes() is the same for every clip and every dataset seed
MODEL_PELVIS = np.array([0.003, -0.351, 0.012])  # model-space pelvis of ``joints``: non-zero, so a reader
# that forgets ``transl`` (or ``joints[0]``) is caught; an arbitrary value, not SMPL-X's
TWO_PERSON_ACTION = 58  # NTU A058 "shaking hands" (sources.md §1.1 two-person classes)
SINGLE_ACTION = {"walk": 42, "wave": 23, "jump": 27, "throw": 7, "arm_raise": 22, "sit": 8}  # NTU-120 ids
_ACTIONS = ("walk", "approach_handshake", "wave", "jump", "approach_handshake", "throw", "arm_raise", "sit")
# (camera, replication) cycle: DSAG's front-facing pairs (C003 R001, C002 R002) and others.
_VIEWS = ((3, 1), (2, 2), (1, 1), (3, 1), (2, 2), (2, 1), (3, 2))
FRONT_VIEWS = frozenset({(3, 1), (2, 2)})
_VIEW_YAW = {(3, 1): 0.0, (2, 2): 0.0, (1, 1): 45.0, (1, 2): -45.0, (2, 1): -45.0, (3, 2): 45.0}  # degrees
QUIRKS = ("gap", "nan_pose", "one_person", "extra_detection", "missing_kinect")


def hand_axes() -> np.ndarray:
    """(30, 3) unit axes, dsag52 joints 22-51 (left hand 15, right hand 15)."""
    a = np.random.default_rng(HAND_AXIS_SEED).normal(size=(30, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _noisy_rotation(R: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    from stages.geometry.rotations import axis_angle_to_matrix

    return axis_angle_to_matrix(rng.normal(scale=sigma, size=R.shape[:-2] + (3,))) @ R


def _person_tracks(m: mo.Motion, yaw: float, frames_e: np.ndarray, rng: np.random.Generator,
                   fps: float = KINECT_FPS) -> dict[str, np.ndarray]:
    """Kinect joints, clean and noisy ExPose tensors of every person of ``m`` (P persons, E frames)."""
    from stages.geometry.rotations import axis_angle_to_matrix
    from stages.readers.expose import KINECT_TO_EXPOSE
    from stages.synth.expose_writer import COLOR_CAMERA
    from stages.synth.ntu_dataset import smpl_to_kinect25

    P, T = m.joints.shape[:2]
    R_wk = _rot_y(yaw)
    mean_root = m.root.reshape(-1, 3).mean(axis=0)
    t = np.array([0.0, -SENSOR_HEIGHT, DISTANCE]) - R_wk @ np.array([mean_root[0], 0.0, mean_root[2]])
    world = m.joints.astype(np.float64)
    smpl_k = world @ R_wk.T + t  # (P, T, 24, 3) Kinect camera space
    # smpl_to_kinect25 turns its input 180 degrees about y and adds its own offset; undo both first so
    # that its output is smpl_k's joints (plus its hand tips).
    flip = _rot_y(np.pi)
    offset = smpl_to_kinect25(np.zeros((1, 24, 3)))[0, 0]
    kinect = smpl_to_kinect25((smpl_k - offset) @ flip.T)  # (P, T, 25, 3), rounded to 0.1 mm
    E = frames_e.size
    smpl_e = smpl_k[:, frames_e] @ KINECT_TO_EXPOSE.T  # (P, E, 24, 3)
    pelvis_e = smpl_e[:, :, 0]
    # rotations
    R_pelvis = axis_angle_to_matrix(m.axis_angle[:, frames_e, 0])
    global_clean = KINECT_TO_EXPOSE @ R_wk @ R_pelvis  # (P, E, 3, 3)
    body_aa = m.axis_angle[:, frames_e, 1:22]
    axes = hand_axes()
    time = frames_e / fps
    amp = rng.uniform(0.3, 0.7, size=(P, 1, 30))
    bias = rng.uniform(-0.15, 0.15, size=(P, 1, 30))
    freq = rng.uniform(0.8, 1.5, size=(P, 1, 30))
    phase = rng.uniform(0, 2 * np.pi, size=(P, 1, 30))
    angles = amp * np.sin(2 * np.pi * freq * time[None, :, None] + phase) + bias  # (P, E, 30)
    hand_clean = angles[..., None] * axes
    noisy_axes = axes + rng.normal(scale=SIGMA_FINGER_AXIS, size=(P, E, 30, 3))
    noisy_axes /= np.linalg.norm(noisy_axes, axis=-1, keepdims=True)
    hand_noisy = angles[..., None] * noisy_axes + rng.normal(scale=SIGMA_HAND, size=(P, E, 30, 3))
    body_noisy = body_aa + rng.normal(scale=SIGMA_BODY, size=body_aa.shape)
    clean = np.concatenate([global_clean[:, :, None], axis_angle_to_matrix(body_aa),
                            axis_angle_to_matrix(hand_clean)], axis=2)  # (P, E, 52, 3, 3)
    noisy = np.concatenate([_noisy_rotation(global_clean, SIGMA_BODY, rng)[:, :, None],
                            axis_angle_to_matrix(body_noisy), axis_angle_to_matrix(hand_noisy)], axis=2)
    betas_person = rng.normal(scale=0.8, size=(P, 1, 10))
    betas = betas_person + rng.normal(scale=SIGMA_BETAS, size=(P, E, 10))
    transl = pelvis_e + rng.normal(scale=SIGMA_TRANSL, size=pelvis_e.shape) - MODEL_PELVIS
    joints_model = smpl_e[:, :, :22] - pelvis_e[:, :, None] + MODEL_PELVIS
    center_clean = COLOR_CAMERA.project_expose(pelvis_e)
    center = center_clean + rng.normal(scale=SIGMA_CENTER_PX, size=center_clean.shape)
    return {"kinect": kinect, "color_xy": COLOR_CAMERA.project_kinect(kinect), "clean": clean.astype(np.float32),
            "noisy": noisy.astype(np.float32), "hand_angles": angles, "betas_person": betas_person[:, 0],
            "betas": betas, "transl": transl, "joints": joints_model, "pelvis_cam": pelvis_e,
            "center_clean": center_clean, "center": center}


def _detections(sample: str, tracks: dict, frames_e: np.ndarray, order: np.ndarray,
                extra: set[int], nan_at: int | None) -> list[tuple[str, int, dict]]:
    """(stem, k, params arrays) per detection, k running over the sample in frame then slot order."""
    from stages.synth.expose_writer import image_stem, params_arrays

    out = []
    k = 0
    for e, frame in enumerate(frames_e):
        slots = [int(p) for p in order[e] if p >= 0] + ([-2] if e in extra else [])
        for slot, p in enumerate(slots):
            src = 0 if p == -2 else p  # the spurious detection reuses person 0, 40 cm to the side
            rot = tracks["noisy"][src, e].astype(np.float64)
            shift = np.array([0.4, 0.0, 0.0]) if p == -2 else np.zeros(3)
            body = rot[1:22].copy()
            if nan_at == e and slot == 0:
                body[4] = np.nan
            stem = image_stem(sample, int(frame))
            arrays = params_arrays(
                "", global_orient=rot[0], body_pose=body, left_hand_pose=rot[22:37], right_hand_pose=rot[37:52],
                betas=tracks["betas"][src, e], center=tracks["center"][src, e] + 120.0 * (p == -2),
                transl=tracks["transl"][src, e] + shift, joints=tracks["joints"][src, e])
            out.append((stem, k, arrays))
            k += 1
    return out


def _h5_rows(sample: str, frames_e: np.ndarray, dets: list[tuple[str, int, dict]]) -> dict[str, list]:
    """The DSAG-h5 rows of one sample: frames with a detection, first 2 detections in the slots."""
    keys = ("global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "betas")
    shapes = {"global_orient": (3, 3), "body_pose": (21, 3, 3), "left_hand_pose": (15, 3, 3),
              "right_hand_pose": (15, 3, 3), "betas": (10,)}
    by_stem: dict[str, list[dict]] = {}
    for stem, _k, arrays in dets:
        by_stem.setdefault(stem, []).append(arrays)
    rows: dict[str, list] = {"file_names": [], **{k: [] for k in keys}}
    for stem in sorted(by_stem):
        rows["file_names"].append(f"{stem}.png")
        for key in keys:
            slot = np.zeros((2,) + shapes[key], np.float32)
            for s, arrays in enumerate(by_stem[stem][:2]):
                slot[s] = arrays[key].reshape(shapes[key])
            rows[key].append(slot)
    return rows


def _plan(n_clips: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    plan = []
    for i in range(n_clips):
        action = _ACTIONS[i % len(_ACTIONS)]
        camera, rep = _VIEWS[i % len(_VIEWS)]
        a = TWO_PERSON_ACTION if action == "approach_handshake" else SINGLE_ACTION[action]
        setup = 1 + (i // 4) % 2  # S001 (cross-setup test) and S002 (train), four samples each in turn
        name = f"S{setup:03d}C{camera:03d}P{1 + i % 106:03d}R{rep:03d}A{a:03d}"
        plan.append({"sample": name, "action": action, "ntu_action": a, "view": [camera, rep],
                     "front": (camera, rep) in FRONT_VIEWS, "frames": int(rng.integers(40, 81)),
                     "seed": int(rng.integers(2**31))})
    return plan


def _assign_quirks(plan: list[dict[str, Any]]) -> dict[str, str]:
    """quirk -> sample: single-person clips get gap, nan_pose, missing_kinect; two-person clips
    one_person, extra_detection (each quirk on its own sample, skipped when none is left)."""
    singles = [p["sample"] for p in plan if p["action"] != "approach_handshake"]
    pairs = [p["sample"] for p in plan if p["action"] == "approach_handshake"]
    out = {}
    for quirk, pool in (("gap", singles), ("nan_pose", singles), ("missing_kinect", singles),
                        ("one_person", pairs), ("extra_detection", pairs)):
        if pool:
            out[quirk] = pool.pop(0)
    return out


def synth_xpose(root: Path, n_clips: int, seed: int, stride: int = STRIDE, quirks: bool = False,
                humanact12_clips: int | None = None) -> dict[str, Any]:
    """Write the synthetic NTU-Xpose and HumanAct12-Xpose inputs under ``root`` (module docstring).

    ``humanact12_clips`` defaults to ``max(1, n_clips // 3)``. With ``quirks``: a sample with a
    frame-id gap (2 missing ExPose frames), one with a NaN in a ``body_pose`` (its npz cannot be
    read), a two-person sample with only one detected person, a two-person sample with a spurious
    third detection on every third frame, and a sample whose ``.skeleton`` file is missing.

    ``truth/xpose_truth.npz`` holds ``hand_axes`` (30, 3), ``meta`` (JSON: samples, quirks, camera,
    noise levels, ...) and per sample ``<sample>.<key>``: ``frame_ids`` (E,) ExPose frames sampled,
    ``order`` (E, 2) the true person in each detection slot (-1: none), ``swapped`` (E,) bool,
    ``rotations`` (E, P, 52, 3, 3) clean dsag52 rotations (ExPose camera frame) by true person,
    ``hand_angles`` (E, P, 30), ``betas`` (P, 10) the per-person constant, ``pelvis_cam`` (E, P, 3),
    ``center_px`` (E, P, 2) clean projected pelvis, ``kinect_xyz`` (T, P, 25, 3). Returns a summary."""
    from stages.readers.humanact12 import FPS as H12_FPS
    from stages.synth.expose_writer import COLOR_CAMERA, VIDEO_SCALE, write_detection, write_dsag_h5, write_video
    from stages.synth.ntu_dataset import BODY_ID
    from stages.synth.ntu_writer import SynthBody, write_skeleton_file

    if n_clips < 1 or stride < 1:
        raise ValueError(f"synth_xpose: n_clips and stride must be >= 1, got {n_clips}, {stride}")
    root = Path(root)
    rng = np.random.default_rng(seed)
    plan = _plan(n_clips, rng)
    applied = _assign_quirks(plan) if quirks else {}
    truth: dict[str, np.ndarray] = {"hand_axes": hand_axes()}
    h5_rows: dict[str, dict[str, list]] = {}
    detection_files = 0
    quirk_detail: dict[str, Any] = {}
    for clip in plan:
        sample, T = clip["sample"], clip["frames"]
        m = mo.generate(clip["action"], T, fps=KINECT_FPS, seed=clip["seed"])
        P = m.joints.shape[0]
        yaw = (np.pi / 2 if P == 2 else np.pi) + np.deg2rad(_VIEW_YAW[tuple(clip["view"])])
        frames_e = np.arange(0, T, stride)
        E = frames_e.size
        tracks = _person_tracks(m, yaw, frames_e, rng)
        order = np.tile(np.arange(2) if P == 2 else np.array([0, -1]), (E, 1))
        swapped = np.zeros(E, bool)
        if P == 2 and applied.get("one_person") != sample:
            swapped = rng.random(E) < SWAP_FRACTION
            swapped[0] = False
            if E > 1 and not swapped.any():
                swapped[1] = True
            order[swapped] = order[swapped][:, ::-1]
        if applied.get("one_person") == sample:
            order[:, 1] = -1
        if applied.get("gap") == sample:
            if E >= 5:
                order[2:4] = -1
                quirk_detail["gap"] = {"sample": sample, "missing": [int(frames_e[2]), int(frames_e[3])]}
            else:
                del applied["gap"]
        extra = set(range(0, E, 3)) if applied.get("extra_detection") == sample else set()
        nan_at = 1 if applied.get("nan_pose") == sample and E > 1 else None
        if applied.get("nan_pose") == sample and nan_at is None:
            del applied["nan_pose"]
        if extra:
            quirk_detail["extra_detection"] = {"sample": sample, "frames": [int(frames_e[e]) for e in sorted(extra)]}
        if nan_at is not None:
            quirk_detail["nan_pose"] = {"sample": sample, "frame": int(frames_e[nan_at]), "key": "body_pose",
                                        "joint": 4}
        # Kinect file (bodies in fixed order, explicit colour pixels)
        if applied.get("missing_kinect") != sample:
            bodies = [[SynthBody(body_id=BODY_ID + 17 * p, xyz=tracks["kinect"][p, f],
                                 color_xy=tracks["color_xy"][p, f]) for p in range(P)] for f in range(T)]
            write_skeleton_file(root / "ntu" / f"{sample}.skeleton", bodies)
        write_video(root / "rgb" / f"{sample}_rgb.avi", np.swapaxes(tracks["color_xy"], 0, 1))
        dets = _detections(sample, tracks, frames_e, order, extra, nan_at)
        for stem, k, arrays in dets:
            write_detection(root / "expose" / sample, stem, k, arrays)
        detection_files += len(dets)
        h5_rows[sample] = _h5_rows(sample, frames_e, dets)
        _add_truth(truth, sample, frames_e, order, swapped, tracks)
        clip.update(persons=P, detections=len(dets), swaps=int(swapped.sum()))
    # h5 chunks: rows of all samples shuffled; the NaN sample alone in chunk_001
    chunks = [[s for s in h5_rows if s != applied.get("nan_pose")]]
    if "nan_pose" in applied:
        chunks.append([applied["nan_pose"]])
    h5_files = []
    for c, members in enumerate(chunks):
        rows = {k: [v for s in members for v in h5_rows[s][k]] for k in h5_rows[members[0]]}
        perm = rng.permutation(len(rows["file_names"]))
        path = root / "expose_h5" / f"chunk_{c:03d}.h5"
        write_dsag_h5(path, [rows["file_names"][i] for i in perm],
                      **{k: np.stack(rows[k])[perm] for k in rows if k != "file_names"})
        h5_files.append(str(path))
    h12 = _synth_humanact12(root, max(1, n_clips // 3) if humanact12_clips is None else humanact12_clips,
                            stride, rng, truth, H12_FPS)
    meta = {"samples": [c["sample"] for c in plan], "plan": plan, "quirks": applied, "quirk_detail": quirk_detail,
            "humanact12": h12["clips"], "stride": stride, "kinect_fps": KINECT_FPS, "camera": COLOR_CAMERA.as_dict(),
            "video_scale": VIDEO_SCALE, "kinect_to_expose": [[-1, 0, 0], [0, -1, 0], [0, 0, 1]],
            "sigmas": {"body": SIGMA_BODY, "hand": SIGMA_HAND, "finger_axis": SIGMA_FINGER_AXIS,
                       "betas": SIGMA_BETAS, "center_px": SIGMA_CENTER_PX, "transl": SIGMA_TRANSL},
            "model_pelvis": MODEL_PELVIS.tolist()}
    truth["meta"] = np.array(json.dumps(meta, sort_keys=True))
    (root / "truth").mkdir(parents=True, exist_ok=True)
    np.savez_compressed(root / "truth" / "xpose_truth.npz", **truth)
    return {"ntu_folder": str(root / "ntu"), "expose_folder": str(root / "expose"), "h5_files": h5_files,
            "rgb_folder": str(root / "rgb"), "humanact12_folder": str(root / "humanact12"),
            "expose_humanact12_folder": str(root / "expose_humanact12"),
            "truth": str(root / "truth" / "xpose_truth.npz"), "samples": meta["samples"],
            "front_samples": [c["sample"] for c in plan if c["front"]], "humanact12_clips": h12["clips"],
            "detection_files": detection_files + h12["detection_files"], "quirks": applied,
            "quirk_detail": quirk_detail, "stride": stride}


def _add_truth(truth: dict, sample: str, frames_e: np.ndarray, order: np.ndarray, swapped: np.ndarray,
               tracks: dict) -> None:
    truth[f"{sample}.frame_ids"] = frames_e.astype(np.int64)
    truth[f"{sample}.order"] = order.astype(np.int8)
    truth[f"{sample}.swapped"] = swapped
    truth[f"{sample}.rotations"] = np.swapaxes(tracks["clean"], 0, 1)
    truth[f"{sample}.hand_angles"] = np.swapaxes(tracks["hand_angles"], 0, 1).astype(np.float32)
    truth[f"{sample}.betas"] = tracks["betas_person"].astype(np.float32)
    truth[f"{sample}.pelvis_cam"] = np.swapaxes(tracks["pelvis_cam"], 0, 1).astype(np.float32)
    truth[f"{sample}.center_px"] = np.swapaxes(tracks["center_clean"], 0, 1).astype(np.float32)
    truth[f"{sample}.kinect_xyz"] = np.swapaxes(tracks["kinect"], 0, 1).astype(np.float32)


def _synth_humanact12(root: Path, n: int, stride: int, rng: np.random.Generator, truth: dict,
                      fps: float) -> dict[str, Any]:
    """Raw HumanAct12 clips plus one front-view ExPose detection per ExPose frame."""
    from stages.synth.action_labels import HUMANACT12_FINE
    from stages.synth.expose_writer import write_detection
    from stages.synth.humanact12_writer import raw_file_name, write_raw_clip

    actions = tuple(HUMANACT12_FINE)
    clips, files = [], 0
    for i in range(n):
        action = actions[i % len(actions)]
        T = int(rng.integers(60, 121))
        m = mo.generate(action, T, fps=fps, seed=int(rng.integers(2**31)))
        fields = {"performer": 1 + i % 12, "group": 1 + (i // 12) % 3, "repetition": 1 + (i // 36) % 4,
                  "action": HUMANACT12_FINE[action]}
        start = 10 * i
        write_raw_clip(root / "humanact12", m.joints[0].astype(np.float64), start_frame=start, **fields)
        clip = raw_file_name(start_frame=start, end_frame=start + T - 1, **fields)[:-len(".npy")]
        frames_e = np.arange(0, T, stride)
        tracks = _person_tracks(m, np.pi, frames_e, rng, fps)
        order = np.tile(np.array([0, -1]), (frames_e.size, 1))
        for stem, k, arrays in _detections(clip, tracks, frames_e, order, set(), None):
            write_detection(root / "expose_humanact12" / clip, stem, k, arrays)
            files += 1
        _add_truth(truth, clip, frames_e, order, np.zeros(frames_e.size, bool), tracks)
        clips.append(clip)
    return {"clips": clips, "detection_files": files}
