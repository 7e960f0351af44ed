"""HumanML3D (index.csv, texts, split lists): its joint set rebuilt from AMASS + HumanAct12 + SMPL+H models, as its
``raw_pose_processing`` notebook does (humanml3d_t2mgpt.md §2), in stages:

* ``hml_index_rows`` (expand): ``index.csv`` -> one row per new name (``000000``);
* ``hml_row`` (1 -> 1): a row whose source path leaves the root is quarantined here, unopened;
* ``hml_rows_by_source`` (global): source clip id -> its rows;
* ``hml_splits`` (global): the split files -> clip id -> split;
* ``hml_pose_data`` (per AMASS clip): SMPL+H joints with HumanML3D's model choice, every
  ``int(fps / 20)``-th frame, (x, y, z) -> (x, z, y);
* ``hml_crops`` (expand over the union of AMASS pose data and HumanAct12 clips): the lead-in
  trim, the ``index.csv`` crop and the x negation, one child per row;
* ``hml_mirror`` (expand): each clip and its mirrored ``M`` copy;
* ``humanml3d_joints`` (1 -> 1): captions from ``texts/<id>.txt`` and the split.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline import Input, Source, SourceFile, stage
from schemas.clip import CLIP_SCHEMA, ClipRecord
from schemas.humanml3d import CAPTIONS, INDEX_ROW, ROWS_BY_SOURCE, SPLITS
from stages.datasets import Dataset, Synth, release_id


def text_id(rel: str) -> str:
    """``texts/000000.txt`` -> ``000000``."""
    return rel.rsplit("/", 1)[-1].rsplit(".", 1)[0]


def _notes(record: ClipRecord, *more: str) -> list[str]:
    notes = record.provenance.get("notes") or []
    return (notes if isinstance(notes, list) else [notes]) + list(more)


@stage(name="hml_index_rows", version="1", inputs={"raw": Input("hml_index")}, output=INDEX_ROW, expand=True)
def hml_index_rows(raw: SourceFile) -> dict:
    """``index.csv``: one child per row, keyed by its new name."""
    from stages.readers.humanml3d import parse_index_csv

    return {row.new_name: {**dataclasses.asdict(row), "file": raw.rel}
            for row in parse_index_csv(raw.read_bytes(), raw.rel)}


@stage(name="hml_row", version="1", inputs={"row": Input("hml_index_rows")}, output=INDEX_ROW)
def hml_row(row: dict) -> dict:
    """Refuse (quarantine) a row whose source path escapes the pose-data root."""
    from stages.readers.paths import PathEscapeError

    if row.get("error"):
        raise PathEscapeError(f"{row['file']} line {row['line']} ({row['new_name']}): {row['error']}")
    return row


@stage(name="hml_rows_by_source", version="1", inputs={"rows": Input("hml_row")}, output=ROWS_BY_SOURCE,
       granularity="global")
def hml_rows_by_source(rows) -> dict:
    """``{source: {source clip id: [rows sorted by new name]}}``."""
    out: dict[str, dict[str, list]] = {}
    for name in rows:  # sorted by new name
        row = rows[name]
        out.setdefault(row["source"], {}).setdefault(row["source_clip_id"], []).append(row)
    return {src: dict(sorted(by_clip.items())) for src, by_clip in sorted(out.items())}


@stage(name="hml_splits", version="1", inputs={"files": Input("hml_splits_files")}, output=SPLITS,
       granularity="global")
def hml_splits(files) -> dict:
    """``train.txt``/``val.txt``/``test.txt`` (+ ``train_val``, ``all``, checked) -> id -> split."""
    from stages.readers.humanml3d import parse_split_file, split_table

    lists = {clip: parse_split_file(files[clip].read_bytes(), files[clip].rel) for clip in files}
    return split_table(lists) if lists else {}


@dataclass(frozen=True)
class PoseDataParams:
    # "humanml3d": the reference's model choice, male model only for gender == "male" as a str
    # (bytes genders, "female" and "neutral" get the female model); "file": the file's gender.
    gender_rule: Literal["humanml3d", "file"] = "humanml3d"
    num_betas: int = 10
    # "step": the reference's every int(fps/20)-th frame (250 fps -> 20.8 fps, 59.99 -> 30 fps);
    # "linear": exactly 20 fps by linear interpolation in time.
    resample: Literal["step", "linear"] = "step"


def humanml3d_gender(source_meta: dict, rule: str) -> str:
    """The SMPL+H gender HumanML3D's ``amass_to_pose`` would pick for this AMASS clip."""
    gender = source_meta.get("gender", "neutral")
    if rule == "file":
        return gender
    return "male" if (gender == "male" and source_meta.get("gender_encoding", "str") == "str") else "female"


@stage(name="hml_pose_data", version="1",
       inputs={"clip": Input("amass_clips"), "models": Input("amass_body_models", broadcast=True)},
       params=PoseDataParams, output=CLIP_SCHEMA)
def hml_pose_data(clip: dict, models: dict, params: PoseDataParams) -> dict:
    """An AMASS clip as HumanML3D's ``pose_data/*.npy``: SMPL+H joints (52), every
    ``int(fps / 20)``-th frame, axes (x, y, z) -> (x, z, y)."""
    from stages.body.models import model_for
    from stages.datasets.amass import AMASS_NUM_BETAS
    from stages.body.models import joints_from_pose
    from stages.readers.humanml3d import TARGET_FPS, amass_pose_data, downsample_step
    from schemas.skeletons import get_mapping

    record = ClipRecord.from_record(clip)
    meta = record.source_meta
    fps_raw = float(meta.get("mocap_framerate_raw", record.fps))
    joints = record.joints[0].astype(np.float64)
    notes = []
    if record.skeleton != "smplh52":
        joints = get_mapping(record.skeleton, "smplh52").apply(joints)
        notes.append(f"{record.skeleton} joints mapped to smplh52 (HumanML3D uses SMPL+H)")
    gender = humanml3d_gender(meta, params.gender_rule)
    model, info = model_for(models, "smplh", gender, params.num_betas)
    _, used = model_for(models, "smplh", meta.get("gender", "neutral"), AMASS_NUM_BETAS)
    if model is not None and record.skeleton == "smplh52" and info == used and params.num_betas == AMASS_NUM_BETAS:
        notes.append(f"SMPL+H {gender} model {info['rel']} (HumanML3D rule '{params.gender_rule}'): the AMASS "
                     f"clip's own joints, {params.num_betas} betas, DMPLs not applied (as the reference)")
    elif model is not None and record.skeleton == "smplh52":
        aa = record.channels["axis_angle"][0].reshape(record.frames, -1)
        betas = np.asarray(meta["betas"][: params.num_betas], dtype=np.float64)
        joints = joints_from_pose(model, aa[:, :3], aa[:, 3:66], betas=betas, transl=record.root[0],
                                  left_hand_pose=aa[:, 66:111], right_hand_pose=aa[:, 111:156]).astype(np.float64)
        notes.append(f"SMPL+H {gender} model {info['rel']} (HumanML3D rule '{params.gender_rule}'), "
                     f"{params.num_betas} betas, DMPLs not applied (as the reference)")
    else:
        notes.append("no SMPL+H model configured: the AMASS clip's own joints (see its notes)")
    if params.resample == "step":
        step = downsample_step(fps_raw)
        pose, fps = amass_pose_data(joints, fps_raw), fps_raw / step
        notes.append(f"every {step}th frame of {fps_raw:g} fps (HumanML3D step int(fps/20); {fps:g} fps)")
    else:
        from stages.body.resample import resample_linear

        pose, fps = amass_pose_data(resample_linear(joints, fps_raw, TARGET_FPS), TARGET_FPS), TARGET_FPS
        notes.append(f"{fps_raw:g} fps resampled to exactly 20 fps (linear in time; not the reference's step rule)")
    out = ClipRecord(
        clip_id=record.clip_id, source=record.source, fps=fps, skeleton="smplh52",
        joints=pose[None].astype(np.float32), valid=np.ones((1, pose.shape[0]), dtype=bool),
        frame="humanml3d_pose_data", source_meta=meta, labels=record.labels, captions=record.captions,
        provenance={**record.provenance, "notes": _notes(record, *notes)})
    return out.validate().to_record()


@stage(name="hml_crops", version="1",
       inputs={"amass": Input("hml_pose_data", optional=True), "humanact12": Input("humanact12_clip", optional=True),
               "rows": Input("hml_rows_by_source", broadcast=True)},
       output=CLIP_SCHEMA, expand=True)
def hml_crops(amass: dict | None, humanact12: dict | None, rows: dict, clip_id: str) -> dict:
    """Every ``index.csv`` row on this source clip: lead-in trim, crop, x negation (AMASS);
    HumanAct12 clips are used as they are. Children are the rows' new names."""
    from stages.readers.humanml3d import IndexRow, crop_index_row

    if amass is not None and humanact12 is not None:
        raise ValueError(f"clip id {clip_id!r} is both an AMASS and a HumanAct12 clip")
    source = "amass" if amass is not None else "humanact12"
    record = ClipRecord.from_record(amass if amass is not None else humanact12)
    out = {}
    for doc in rows.get(source, {}).get(clip_id, []):
        row = IndexRow(**{k: v for k, v in doc.items() if k != "file"})
        joints = crop_index_row(record.joints[0], row)
        frame = "humanml3d" if source == "amass" else record.frame
        note = (f"index.csv line {row.line}: lead-in trim, frames [{row.start_frame}:{row.end_frame}] at 20 fps, "
                f"x negated" if source == "amass" else f"index.csv line {row.line}: HumanAct12 clip used as is")
        out[row.new_name] = ClipRecord(
            clip_id=row.new_name, source="humanml3d", fps=record.fps, skeleton=record.skeleton,
            joints=np.ascontiguousarray(joints[None], dtype=np.float32),
            valid=np.ones((1, joints.shape[0]), dtype=bool), frame=frame,
            source_meta={"source": source, "source_clip": clip_id, "dataset": row.dataset,
                         "index_line": row.line, "start_frame": row.start_frame, "end_frame": row.end_frame},
            labels=record.labels,
            provenance={**record.provenance, "notes": _notes(record, note)}).validate().to_record()
    return out


@dataclass(frozen=True)
class MirrorParams:
    # "reference": HumanML3D's swap lists as they are (SMPL-24's two hand joints stay unswapped);
    # "fixed": those two are swapped as well.
    mode: Literal["reference", "fixed"] = "reference"


@stage(name="hml_mirror", version="1", inputs={"clip": Input("hml_crops")}, params=MirrorParams,
       output=CLIP_SCHEMA, expand=True)
def hml_mirror(clip: dict, params: MirrorParams, clip_id: str) -> dict:
    """The clip and its mirror ``M<id>`` (x negated, HumanML3D's left/right joint swap)."""
    from stages.readers.humanml3d import mirror_joints

    record = ClipRecord.from_record(clip)
    mirrored = ClipRecord(
        clip_id=f"M{clip_id}", source=record.source, fps=record.fps, skeleton=record.skeleton,
        joints=np.ascontiguousarray(mirror_joints(record.joints[0], params.mode)[None], dtype=np.float32),
        valid=record.valid,
        frame=record.frame, source_meta={**record.source_meta, "mirror_of": clip_id}, labels=record.labels,
        provenance={**record.provenance, "notes": _notes(record, f"mirrored: x negated, left/right joints swapped "
                                                                 f"(HumanML3D swap lists, mode {params.mode})")})
    return {clip_id: clip, f"M{clip_id}": mirrored.validate().to_record()}


@stage(name="humanml3d_joints", version="1",
       inputs={"clip": Input("hml_mirror"), "texts": Input("hml_texts", optional=True),
               "original_texts": Input("hml_texts_of_original", optional=True),
               "splits": Input("hml_splits", broadcast=True)},
       output=CLIP_SCHEMA)
def humanml3d_joints(clip: dict, texts: SourceFile | None, original_texts: dict | None, splits: dict,
                     clip_id: str) -> dict:
    """A HumanML3D clip with its captions (``texts/<id>.txt``; for an ``M`` clip without its own
    file, the original's captions with left/right swapped) and its split."""
    from stages.readers.humanml3d import mirror_caption, parse_text_file, to_captions

    record = ClipRecord.from_record(clip)
    notes = []
    if texts is not None:
        lines = parse_text_file(texts.read_bytes(), texts.rel)
        record.captions = to_captions(lines)
        record.source_meta = {**record.source_meta, "tokens": [line.tokens for line in lines]}
    elif clip_id.startswith("M") and original_texts is not None:
        record.captions = [{**c, "text": mirror_caption(c["text"])} for c in original_texts["captions"]]
        notes.append("captions: the original's with left/right swapped (no M text file)")
    record.source_meta = {**record.source_meta, "split": splits.get(clip_id)}
    if notes:
        record.provenance = {**record.provenance, "notes": _notes(record, *notes)}
    return record.validate().to_record()


@stage(name="hml_texts_of_original", version="1", inputs={"mirror": Input("hml_mirror"),
                                                           "texts": Input("hml_texts", optional=True)},
       output=CAPTIONS, expand=True)
def hml_texts_of_original(mirror: dict, texts: SourceFile | None, clip_id: str) -> dict:
    """The captions of an original clip, offered to its ``M`` copy under the ``M`` id."""
    from stages.readers.humanml3d import parse_text_file, to_captions

    if clip_id.startswith("M") or texts is None:
        return {}
    return {f"M{clip_id}": {"captions": to_captions(parse_text_file(texts.read_bytes(), texts.rel))}}


DATASET = Dataset(
    name="humanml3d", title="HumanML3D (index.csv, texts, splits)",
    sources=(Source("hml_index", pattern="index.csv", clip_id=release_id, optional=True),
             Source("hml_texts", pattern="texts/*.txt", clip_id=text_id, optional=True, supplementary=True),
             Source("hml_splits_files", pattern="{train,val,test,train_val,all}.txt", optional=True,
                    supplementary=True)),
    stages=(hml_index_rows, hml_row, hml_rows_by_source, hml_splits, hml_pose_data, hml_crops, hml_mirror,
            hml_texts_of_original, humanml3d_joints),
    synth=Synth(write="stages.synth.datasets:write_humanml3d", seed_slot=5, needs=("amass", "humanact12"),
                release_by="amass"),
    example_paths={"hml_index": "raw/humanml3d", "hml_texts": "raw/humanml3d", "hml_splits_files": "raw/humanml3d"},
    docs=("docs/sources.md", "HumanML3D"),
)
