"""Stages of the Xpose refinement DAGs (``dags/ntu_xpose.py``, ``dags/humanact12_xpose.py``).

ExPose detections -> one sample per video (grouped) -> selection, person pairing, Kinect
trajectory, crop/pad (``*_xpose_sequence``) -> temporal smoothing -> finger axes (a global reduce)
-> finger refinement -> DSAG and ACTOR layouts, plus a run report. The ExPose samples come from
``stages/datasets/expose.py``. :func:`refinement_stages` builds the shared tail under a prefix, so
that the NTU and HumanAct12 DAGs keep separate outputs in one workspace. docs/xpose.md explains
every step and mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pipeline import Input, family, notice
from schemas.xpose import FINGER_AXES, XPOSE_ACTOR, XPOSE_DSAG, XPOSE_JSON, XPOSE_SEQUENCE
from stages.xpose.selection import FRONT_VIEWS

HAND = slice(22, 52)


# -- selection, pairing, trajectory ---------------------------------------------------------------

@dataclass(frozen=True)
class SequenceParams:
    classes: Literal["released94", "no_contact", "all"] = "released94"
    views: tuple[str, ...] = FRONT_VIEWS
    stride: int = 4  # frame-id step of the ExPose frames (the extraction stride)
    length: int = 64  # crop / pad to the model length (DSAG 64; the release's step 1 used 75)
    # ntu1: NTU ids (1-based), what DSAG's pose.py reads; position0 / ntu0: see stages/xpose/selection.py
    label_space: Literal["ntu1", "position0", "ntu0"] = "ntu1"
    pairing: Literal["position", "facing"] = "position"
    # "auto": per frame for ExPose's per-detection npz files (their slot order is the detector's
    # score order, a new one every frame), once per sequence for the h5 layout (tracked slots).
    pairing_scope: Literal["auto", "sequence", "frame"] = "auto"


def _check_sample(sample, clip_id: str, stride: int) -> None:
    from stages.readers.expose import frame_gaps

    gaps = frame_gaps(sample, stride)
    if gaps:
        shown = ", ".join(f"{a}-{b}" for a, b in gaps[:5])
        raise ValueError(f"{clip_id}: ExPose frame ids have gaps at stride {stride} (missing frame ids {shown}"
                         f"{', ...' if len(gaps) > 5 else ''}); re-run ExPose on those frames")
    bad = sample.present & ~np.isfinite(sample.rotations).all(axis=(-3, -2, -1))
    if bad.any():
        f, p = np.argwhere(bad)[0]
        raise ValueError(f"{clip_id}: NaN/inf pose for person slot {p} at frame id {sample.frame_ids[f]}")


def _model(model_choice: dict):
    if not model_choice.get("path"):
        return None
    from stages.body.models import BodyModelConfig, load_body_model

    return load_body_model(BodyModelConfig("smplx", model_choice["path"], model_choice["gender"],
                                           model_choice["num_betas"]))


def _expose_joints_cam(rotations: np.ndarray, rest: np.ndarray, pelvis_cam: np.ndarray) -> np.ndarray:
    """SMPL-X joints (F, 2, 52, 3) in the ExPose camera frame (for the facing rule)."""
    from stages.xpose.layout import local_joints

    x = local_joints(np.nan_to_num(rotations, nan=0.0), rest).astype(np.float64)  # absent slots: masked later
    pelvis = np.where(np.isfinite(pelvis_cam), pelvis_cam, 0.0)
    return x - x[:, :, :1] + pelvis[:, :, None, :]


def _finish_sequence(rot_kinect: np.ndarray, present: np.ndarray, root: np.ndarray, wrists: np.ndarray,
                     rest: np.ndarray, frame_ids: np.ndarray, length: int, meta: dict) -> dict:
    from stages.xpose.selection import crop_or_pad

    eye = np.eye(3, dtype=np.float32)
    rot = np.where(present[..., None, None, None], np.nan_to_num(rot_kinect), eye).astype(np.float32)
    arrays, n = crop_or_pad({"rotations": rot, "valid": present, "root": root.astype(np.float32),
                             "wrists": wrists.astype(np.float32), "frame_ids": frame_ids.astype(np.int64)},
                            length, fill={"rotations": eye, "valid": False, "frame_ids": -1})
    arrays["root"] = np.where(arrays["valid"][..., None], arrays["root"], 0.0).astype(np.float32)
    arrays["wrists"] = np.where(arrays["valid"][..., None, None], arrays["wrists"], 0.0).astype(np.float32)
    meta = {**meta, "frames": int(n), "length": int(length)}
    return {**arrays, "rest": rest.astype(np.float32), "meta": meta}


@family(version="1", params=SequenceParams, output=XPOSE_SEQUENCE, expand=True)
def ntu_sequence(expose: dict, kinect: dict | None, model: dict, params: SequenceParams, clip_id: str) -> dict:
    """One NTU sample: kept or not, paired with its Kinect bodies, on the Kinect trajectory."""
    from schemas.clip import ClipRecord
    from stages.readers.expose import ExposeSample
    from stages.readers.ntu_naming import parse_ntu_name
    from stages.xpose import layout, pairing, selection, trajectory

    if selection.keep_reason(clip_id, params.classes, params.views) is not None:
        return {}  # filtered out by class or view: no output, no error
    sample = ExposeSample.from_record(expose)
    _check_sample(sample, clip_id, params.stride)
    if kinect is None:
        raise ValueError(f"{clip_id}: no Kinect .skeleton file for this sample in source 'ntu' "
                         f"(the global trajectory and the person pairing need it)")
    clip = ClipRecord.from_record(kinect)
    name = parse_ntu_name(clip_id)
    ids = sample.frame_ids
    if ids[-1] >= clip.frames:
        raise ValueError(f"{clip_id}: ExPose frame id {int(ids[-1])} is past the Kinect file's {clip.frames} frames")
    if clip.actors > 2:
        raise ValueError(f"{clip_id}: {clip.actors} Kinect bodies after tracking; Xpose pairs at most 2")
    kinect_joints = pairing.kinect_frames(clip.joints, clip.valid, ids, persons=2)  # (F, 2, 25, 3), NaN absent
    kinect_valid = np.isfinite(kinect_joints).all(axis=(2, 3))
    people = int(sample.present.any(axis=0).sum())
    bodies = int(kinect_valid.any(axis=0).sum())
    if name.two_person and min(people, bodies) < 2:
        raise ValueError(f"{clip_id}: two-person class A{name.action:03d} but only {min(people, bodies)} "
                         f"person(s) found (ExPose {people}, Kinect {bodies})")
    body_model = _model(model)
    rest, rest_note = layout.rest_skeletons(sample.betas, sample.present, body_model)
    # The facing rule in one frame (Kinect's): ExPose joints taken out of the camera frame first.
    joints_k = _expose_joints_cam(sample.rotations, rest, sample.joints_cam) @ layout.EXPOSE_TO_KINECT.T
    joints_k[~sample.present] = np.nan
    method = params.pairing
    has_px = bool(np.isfinite(sample.center_px[sample.present]).all()) and "color_xy" in clip.channels
    if method == "position" and not has_px:
        notice("no ExPose box centres or Kinect colour coordinates; persons paired by the facing rule")
        method = "facing"
    kinect_xy = None
    if has_px:
        color = clip.channels["color_xy"][:2].astype(np.float64)
        kinect_xy = pairing.kinect_pixel_centers(color, ids)
        if kinect_xy.shape[1] < 2:
            kinect_xy = np.concatenate([kinect_xy, np.full((len(ids), 2 - kinect_xy.shape[1], 2), np.nan)], axis=1)
    scope = params.pairing_scope if params.pairing_scope != "auto" else (
        "frame" if sample.layout == "npz" else "sequence")
    result = pairing.pair_persons(
        sample.center_px.astype(np.float64) if has_px else None, kinect_xy,
        expose_joints=joints_k, kinect_joints=kinect_joints, method=method, scope=scope,
        expose_present=sample.present, kinect_present=kinect_valid)
    order = result.order
    rot = pairing.apply_pairing(sample.rotations, order)
    present = pairing.apply_pairing(sample.present, order, fill=False) & kinect_valid
    # One rest skeleton per Kinect body: the betas of the ExPose slots paired with it, frame by frame.
    betas = pairing.apply_pairing(sample.betas, order)
    rest, rest_note = layout.rest_skeletons(np.nan_to_num(betas), present, body_model)
    traj = trajectory.kinect_trajectory(clip.joints, clip.valid, ids, persons=2)
    root = np.swapaxes(np.nan_to_num(np.asarray(traj["root"], np.float64)), 0, 1)
    wrists = np.swapaxes(np.nan_to_num(np.asarray(traj["wrists"], np.float64)), 0, 1)
    summary = result.summary()
    meta = {"sample": clip_id, "dataset": "ntu", "split": selection.cross_setup_split(clip_id),
            "action": name.action, "label": selection.label_of(name.action, params.classes, params.label_space),
            "label_space": selection.label_space_record(params.classes, params.label_space),
            "view": selection.view_of(clip_id), "two_person": bool(name.two_person),
            "persons": int(min(people, bodies)),
            "frame": "kinect_camera", "stride": params.stride, "rest": rest_note,
            "pairing": summary,
            "expose_layout": sample.layout, "sources": sample.source_files}
    return {clip_id: _finish_sequence(layout.expose_root_to_kinect(rot), present, root, wrists, rest,
                                      ids, params.length, meta)}


@dataclass(frozen=True)
class HumanAct12SequenceParams:
    stride: int = 4  # frame-id step of the ExPose frames (the extraction stride, as for NTU)
    length: int = 64
    # coarse1: coarse codes 1..12, what DSAG's loader reads; coarse0: ACTOR's 0..11; fine1 / fine0: the 34 fine codes
    label_space: Literal["coarse1", "coarse0", "fine1", "fine0"] = "coarse1"


@family(version="1", params=HumanAct12SequenceParams, output=XPOSE_SEQUENCE, expand=True)
def humanact12_sequence(expose: dict, joints: dict | None, model: dict, params: HumanAct12SequenceParams,
                        clip_id: str) -> dict:
    """One HumanAct12 clip: one person, root from the HumanAct12 joints (SMPL joint 0)."""
    from schemas.clip import ClipRecord
    from stages.readers.expose import ExposeSample
    from stages.xpose import layout, selection, trajectory

    sample = ExposeSample.from_record(expose)
    _check_sample(sample, clip_id, params.stride)
    if joints is None:
        raise ValueError(f"{clip_id}: no HumanAct12 .npy file for this clip in source 'humanact12'")
    clip = ClipRecord.from_record(joints)
    ids = sample.frame_ids
    if ids[-1] >= clip.frames:
        raise ValueError(f"{clip_id}: ExPose frame id {int(ids[-1])} is past the HumanAct12 file's {clip.frames} frames")
    traj = trajectory.humanact12_root(clip.joints[0].astype(np.float64), ids)
    rest, rest_note = layout.rest_skeletons(sample.betas, sample.present, _model(model))
    present = sample.present.copy()
    present[:, 0] &= np.asarray(traj["valid"]).reshape(len(ids), -1)[:, 0]
    present[:, 1] = False
    root = np.zeros((len(ids), 2, 3))
    root[:, 0] = np.asarray(traj["root"]).reshape(len(ids), 3)
    wrists = np.zeros((len(ids), 2, 2, 3))
    wrists[:, 0] = np.asarray(traj["wrists"]).reshape(len(ids), 2, 3)
    # HumanAct12 has no official split (Mathux/ACTOR#11; models_dsag_umcvae.md §7): all train.
    meta = {"sample": clip_id, "dataset": "humanact12", "split": "train", "labels": clip.labels,
            "label": selection.humanact12_label(clip.labels, params.label_space, clip_id),
            "label_space": selection.humanact12_label_space_record(params.label_space), "frame": "expose_camera",
            "stride": params.stride, "rest": rest_note, "two_person": False, "persons": 1,
            "expose_layout": sample.layout, "sources": sample.source_files}
    return {clip_id: _finish_sequence(sample.rotations, present, root, wrists, rest, ids, params.length, meta)}


# -- smoothing, finger axes, refinement, layouts, report ---------------------------------------

@dataclass(frozen=True)
class BatchParams:
    batch_size: int = 0  # 0: no batches (paper/closed/fidelity); 100: the release's batches


@family(version="1", params=BatchParams, output=XPOSE_JSON, granularity="global")
def batch_plan(sequences, params: BatchParams) -> dict:
    """The release's batches over the sorted clip ids: clip -> [batch, sequences in it]. Empty when
    batch_size is 0, so that adding a clip changes nothing downstream in batch-free modes."""
    if params.batch_size <= 0:
        return {"batch_size": 0, "clips": {}}
    clips = sorted(sequences)
    size = params.batch_size
    return {"batch_size": size, "clips": {c: [i // size, len(clips[(i // size) * size:(i // size + 1) * size])]
                                          for i, c in enumerate(clips)}}


@dataclass(frozen=True)
class SmoothParams:
    mode: Literal["released", "paper", "closed", "fidelity"] = "closed"
    iterations: int = 100
    lr: float = 10.0
    lambda_body: float = 1.0
    lambda_hand: float = 0.1


def _persons_first(record: dict) -> tuple[np.ndarray, np.ndarray]:
    return np.swapaxes(record["rotations"], 0, 1), np.swapaxes(record["valid"], 0, 1)


@family(version="1", params=SmoothParams, output=XPOSE_SEQUENCE)
def smoothed(sequence: dict, batches: dict, params: SmoothParams, clip_id: str) -> dict:
    """Temporal smoothing of both persons' rotations (persons as sequences)."""
    from stages.xpose.smoothing import smooth

    R, valid = _persons_first(sequence)
    kwargs: dict[str, Any] = {"mode": params.mode, "iterations": params.iterations, "lr": params.lr,
                              "lambda_body": params.lambda_body, "lambda_hand": params.lambda_hand}
    if params.mode == "released":
        entry = batches["clips"].get(clip_id)
        if entry is None:
            raise ValueError("released smoothing needs the release's batches: set [params.<dag>_xpose_batches] "
                             "batch_size = 100")
        kwargs["part_of_batch"] = int(entry[1])  # the N of the release's batch mean
        R = np.where(valid[..., None, None, None], R, 0.0).astype(np.float32)  # the release pads with zeros
    result = smooth(R, valid, **kwargs)
    out = dict(sequence)
    out["rotations"] = np.ascontiguousarray(np.swapaxes(np.asarray(result.rotmats, np.float32), 0, 1))
    out["meta"] = {**sequence["meta"], "smoothing": _jsonable(result.meta)}
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else round(float(value), 9)
    if isinstance(value, np.integer):
        return int(value)
    return value


@dataclass(frozen=True)
class FingerParams:
    mode: Literal["released", "paper", "closed"] = "closed"
    scope: Literal["dataset", "batch"] = "dataset"


def _finger_valid(record: dict, mode: str) -> np.ndarray:
    """(P, T) frames that enter the finger fit; released mode drops a full sequence's last frame."""
    from stages.xpose.selection import released_length

    valid = np.swapaxes(record["valid"], 0, 1).copy()
    if mode == "released":
        n, T = int(record["meta"]["frames"]), valid.shape[1]
        valid[:, released_length(n, T):] = False
    return valid


@family(version="1", params=FingerParams, output=FINGER_AXES, granularity="global")
def finger_axes(smoothed_clips, batches, params: FingerParams) -> dict:
    """Median axis per hand joint over the whole dataset (``dataset``) or per release batch and
    person slot (``batch``), from the smoothed rotations. Only each clip's hand rotation vectors
    are kept while pooling (30 x 3 floats per valid frame)."""
    from stages.xpose.fingers import axes_from_samples, axis_samples, pool_samples

    plan = batches["*"] if "*" in batches else batches
    method = "released" if params.mode == "released" else "robust"
    pools: dict[str, list] = {}
    for clip in sorted(smoothed_clips):
        rec = smoothed_clips[clip]
        R, _ = _persons_first(rec)
        valid = _finger_valid(rec, params.mode)
        if params.scope == "dataset":
            pools.setdefault("*", []).append(axis_samples(R, valid))
            continue
        entry = plan["clips"].get(clip)
        if entry is None:
            raise ValueError("finger scope 'batch' needs the release's batches: set "
                             "[params.<dag>_xpose_batches] batch_size = 100")
        for p in range(R.shape[0]):
            pools.setdefault(f"b{entry[0]:05d}/p{p}", []).append(axis_samples(R[p:p + 1], valid[p:p + 1]))
    keys = [k for k in sorted(pools) if sum(s.frames for s in pools[k])]
    axes = np.zeros((len(keys), 30, 3))
    frames = np.zeros(len(keys), np.int64)
    for i, key in enumerate(keys):
        pooled = pool_samples(pools[key])
        axes[i] = axes_from_samples(pooled, method)
        frames[i] = pooled.frames
    return {"axes": axes, "frames": frames, "meta": {"groups": keys, "method": method, "mode": params.mode,
                                                      "scope": params.scope}}


@family(version="1", output=XPOSE_SEQUENCE)
def refined(sequence: dict, axes: dict, batches: dict, clip_id: str) -> dict:
    """Finger single-axis refinement of both persons with the axes of the clip's scope (mode and
    scope are the finger-axes stage's: one setting for both)."""
    from stages.xpose.fingers import refine_fingers

    params = FingerParams(mode=axes["meta"]["mode"], scope=axes["meta"]["scope"])
    R, _ = _persons_first(sequence)
    valid = _finger_valid(sequence, params.mode)
    groups = axes["meta"]["groups"]
    out_R = R.copy()
    residuals = []
    for p in range(R.shape[0]):
        if not valid[p].any():
            continue
        if params.scope == "dataset":
            g = groups.index("*")
        else:
            g = groups.index(f"b{batches['clips'][clip_id][0]:05d}/p{p}")
        kwargs: dict[str, Any] = {"mode": params.mode, "axes": axes["axes"][g]}
        if params.mode == "released":
            kwargs["pooled_frames"] = int(axes["frames"][g])
        res = refine_fingers(R[p:p + 1], valid[p:p + 1], **kwargs)
        out_R[p] = np.asarray(res.rotmats, np.float32)[0]
        residuals.append({"person": p, "geodesic_rms_deg": _jsonable(res.geodesic_rms_deg),
                          "fit_loss": _jsonable(res.fit_loss)})
    out = dict(sequence)
    out["rotations"] = np.ascontiguousarray(np.swapaxes(out_R, 0, 1))
    out["meta"] = {**sequence["meta"], "fingers": {"mode": params.mode, "scope": params.scope,
                                                  "residuals": residuals}}
    return out


@family(version="1", output=XPOSE_DSAG)
def dsag_layout(sequence: dict) -> dict:
    """The DSAG training layout of one sample (docs/xpose.md)."""
    from stages.xpose.layout import dsag_arrays

    arrays = dsag_arrays(sequence["rotations"], sequence["valid"], sequence["rest"].astype(np.float64),
                         sequence["root"], int(sequence["meta"]["frames"]))
    meta = {**sequence["meta"], "rot6d": "interleaved_columns", "root_residual": "[person 1, person 2 - person 1]"}
    return {**arrays, "meta": meta}


@family(version="1", output=XPOSE_ACTOR)
def actor_layout(sequence: dict) -> dict:
    """ACTOR's pickle entry for person 1: ``poses`` axis-angle, ``joints3D``, label ``y`` as ACTOR
    reads it, a 0-based class index (a 1-based ``ntu1`` / ``coarse1`` label is shifted and its space
    renamed ``ntu0`` / ``coarse0``)."""
    from stages.xpose.layout import actor_arrays
    from stages.xpose.selection import first_class_id, zero_based_space

    n = int(sequence["meta"]["frames"])
    arrays = actor_arrays(sequence["rotations"], sequence["valid"], sequence["rest"].astype(np.float64),
                          sequence["root"], n)
    space = dict(sequence["meta"]["label_space"])
    y = int(sequence["meta"]["label"]) - first_class_id(space.get("space"))
    space.update(space=zero_based_space(space["space"]), first_id=0)
    return {**arrays, "meta": {"y": y, "label_space": space,
                               "sample": sequence["meta"]["sample"], "split": sequence["meta"]["split"],
                               "translation": "relative to frame 0", "rotations": "axis-angle, dsag52 order"}}


@family(version="1", output=XPOSE_JSON, granularity="global")
def run_report(sequences, refined_clips) -> dict:
    """Counts, the pairing rules' agreement over two-person samples, and per-joint finger residuals."""
    agree, frames, two = 0.0, 0, 0
    splits: dict[str, int] = {}
    for clip in sorted(sequences):
        meta = sequences[clip]["meta"]
        splits[meta["split"]] = splits.get(meta["split"], 0) + 1
        pairing = meta.get("pairing") or {}
        if meta.get("two_person") and pairing.get("agreement") is not None and pairing.get("agreement_frames"):
            two += 1
            agree += pairing["agreement"] * pairing["agreement_frames"]
            frames += pairing["agreement_frames"]
    rate = agree / frames if frames else None
    if two:
        notice(f"person pairing: the facing rule agrees with the position rule on "
               f"{100 * rate:.1f}% of {frames} decidable frames of {two} two-person samples")
    return {"samples": len(sequences), "splits": splits, "two_person_samples": two,
            "pairing_agreement": None if rate is None else round(rate, 6), "decidable_frames": frames,
            "refined": len(refined_clips)}


def refinement_stages(prefix: str, sequence_stage: str) -> list:
    """The shared tail: ``<prefix>_xpose_{batches,smoothed,finger_axes,refined,dsag,actor,report}``."""
    p = f"{prefix}_xpose"
    batches = batch_plan.instance(f"{p}_batches", inputs={"sequences": Input(sequence_stage)})
    smooth_st = smoothed.instance(f"{p}_smoothed", inputs={"sequence": Input(sequence_stage),
                                                           "batches": Input(batches.name, broadcast=True)})
    axes = finger_axes.instance(f"{p}_finger_axes", inputs={"smoothed_clips": Input(smooth_st.name),
                                                            "batches": Input(batches.name)})
    refine_st = refined.instance(f"{p}_refined", inputs={"sequence": Input(smooth_st.name),
                                                         "axes": Input(axes.name, broadcast=True),
                                                         "batches": Input(batches.name, broadcast=True)})
    dsag = dsag_layout.instance(f"{p}_dsag", inputs={"sequence": Input(refine_st.name)})
    actor = actor_layout.instance(f"{p}_actor", inputs={"sequence": Input(refine_st.name)})
    report = run_report.instance(f"{p}_report", inputs={"sequences": Input(sequence_stage),
                                                        "refined_clips": Input(refine_st.name)})
    return [batches, smooth_st, axes, refine_st, dsag, actor, report]


def xpose_chain(prefix: str, sequence, inputs: dict, view) -> list:
    """One dataset's Xpose stages: ``<prefix>_xpose_sequence`` (an instance of the family
    ``sequence`` over ``inputs``), the shared refinement tail and the shards of ``view``."""
    from stages.steps.shards import view_stages

    seq = sequence.instance(f"{prefix}_xpose_sequence", inputs=inputs)
    return [seq, *refinement_stages(prefix, seq.name), *view_stages(view)]
