"""AMASS and BABEL stages: motion files -> clip records; BABEL release JSONs -> segment tables
on those clips -> labelled segment clips.

* ``amass_body_models`` (global): the SMPL+H / SMPL-X model files in ``[sources.body_models]``,
  by type and gender.
* ``amass_clips`` (expand, one child per motion file, none for a subject ``shape.npz``).
* ``babel_sequences`` (expand): one child per sequence of each release JSON (``<file>/<sid>``).
* ``babel_sequence`` (1 -> 1): refuses a sequence whose ``feat_p`` leaves the AMASS root, so
  that sequence alone is quarantined.
* ``babel_index`` (global): AMASS clip id -> the BABEL sequences on it (dense and extra files).
* ``babel_annotations`` (expand): an annotated AMASS clip's sequences and segment table (JSON,
  not another copy of the clip).
* ``babel_label_index`` (global) and ``babel_segments`` (expand, annotation joined with the AMASS
  clip): one clip per labelled segment.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Literal

from pipeline import Input, notice, stage
from pipeline.sources import SourceFile
from schemas.babel import BABEL_ANNOTATION, BABEL_INDEX, BABEL_SEQUENCE, LABEL_INDEX
from schemas.body_models import BODY_MODELS
from schemas.clip import CLIP_SCHEMA, ClipRecord

AMASS_NUM_BETAS = 10  # shape coefficients the SMPL+H / SMPL-X models take (smplx: 10 for AMASS's 16-beta files)

@stage(name="amass_body_models", version="1", inputs={"files": Input("body_models")}, output=BODY_MODELS,
       granularity="global")
def amass_body_models(files) -> dict:
    """``{model_type: {gender: {path, rel, digest}}}`` of the SMPL+H and SMPL-X files found.
    Their digests are in this output, so replacing a model file reruns the clips that use it."""
    from stages.body_models import model_file_kind

    found: dict[str, dict[str, dict]] = {}
    for clip in files:
        f = files[clip]
        kind = model_file_kind(f.rel)
        if kind is None:
            continue
        model_type, gender = kind
        if model_type not in ("smplh", "smplx"):
            continue
        if gender in found.get(model_type, {}):
            raise ValueError(f"body_models: two {model_type} {gender} model files: "
                             f"{found[model_type][gender]['rel']} and {f.rel}")
        found.setdefault(model_type, {})[gender] = {"path": f.path, "rel": f.rel, "digest": f.digest}
    return found


@functools.lru_cache(maxsize=8)
def _cached_model(model_type: str, path: str, gender: str, digest: str, num_betas: int):
    from stages.body_models import BodyModelConfig, load_body_model

    return load_body_model(BodyModelConfig(model_type, path, gender, num_betas))


def model_for(models: dict, model_type: str, gender: str, num_betas: int = 10):
    """The loaded model of ``model_type`` for ``gender`` (falling back to neutral), or None."""
    by_gender = models.get(model_type, {})
    info = by_gender.get(gender) or by_gender.get("neutral")
    if info is None:
        return None, None
    return _cached_model(model_type, info["path"], gender if gender in by_gender else "neutral",
                         info["digest"], num_betas), info


def _peek_layout(path: str) -> tuple[str, str]:
    """(model type, gender) of an AMASS file without reading its motion."""
    from stages.readers.amass import peek_amass

    return peek_amass(path)


@stage(name="amass_clips", version="1",
       inputs={"raw": Input("amass"), "models": Input("amass_body_models", broadcast=True)},
       output=CLIP_SCHEMA, expand=True)
def amass_clips(raw: SourceFile, models: dict, clip_id: str) -> dict:
    """One AMASS ``.npz`` (SMPL+H G or SMPL-X G). Joints from the file's own gender model when
    ``[sources.body_models]`` has one, else the default skeleton. Subject ``shape.npz`` files
    give no clip (a notice says so)."""
    from stages.readers.amass import NoMotionData, read_amass_npz
    from stages.readers.paths import PathEscapeError, inside_root

    if not inside_root(raw.path, raw.rel):
        raise PathEscapeError(f"{raw.rel}: resolves outside the AMASS source root (a symlink out?); refused")
    try:
        model_type, gender = _peek_layout(raw.path)
    except NoMotionData as exc:
        notice(str(exc))
        return {}
    model, _ = model_for(models, model_type, gender, AMASS_NUM_BETAS)
    record = read_amass_npz(raw.path, rel=raw.rel, digest=raw.digest, body_model=model)
    return {clip_id: record.validate().to_record()}


# -- BABEL ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BabelPathParams:
    # BABEL's first feat_p component -> the folder it has under your AMASS root. Empty: drop it
    # (BABEL "CMU/CMU/01/01_01_poses.npz" -> AMASS "CMU/01/01_01_poses.npz").
    folder_map: dict[str, str] = field(default_factory=dict)


@stage(name="babel_sequences", version="1", inputs={"raw": Input("babel")}, params=BabelPathParams,
       output=BABEL_SEQUENCE, expand=True)
def babel_sequences(raw: SourceFile, params: BabelPathParams, clip_id: str) -> dict:
    """One release JSON -> one child ``<file>/<sid>`` per sequence, with the AMASS clip id its
    ``feat_p`` names (or the reason it names none)."""
    from stages.readers.babel import amass_clip_id, amass_rel_path, load_babel_json, sequence_to_json
    from stages.readers.errors import ReaderError

    out = {}
    for seq in load_babel_json(raw.read_bytes(), raw.rel):
        doc = sequence_to_json(seq)
        try:
            doc["amass_clip"] = amass_clip_id(amass_rel_path(seq.feat_p, params.folder_map or None,
                                                             where=f"{raw.rel}: sequence {seq.sid} feat_p"))
            doc["error"] = None
        except ReaderError as exc:
            doc["amass_clip"], doc["error"] = None, str(exc)
        out[f"{clip_id}/{seq.sid}"] = doc
    return out


@stage(name="babel_sequence", version="1", inputs={"seq": Input("babel_sequences")}, output=BABEL_SEQUENCE)
def babel_sequence(seq: dict) -> dict:
    """A sequence whose ``feat_p`` is refused (``..``, absolute, ...) stops here, quarantined."""
    from stages.readers.paths import PathEscapeError

    if seq.get("error"):
        raise PathEscapeError(seq["error"])
    return seq


@stage(name="babel_index", version="1", inputs={"seqs": Input("babel_sequence")}, output=BABEL_INDEX,
       granularity="global")
def babel_index(seqs) -> dict:
    """AMASS clip id -> its BABEL sequences (every file, sorted by file and sid)."""
    index: dict[str, list] = {}
    for key in seqs:  # sorted by clip id: "<file>/<sid>"
        doc = seqs[key]
        index.setdefault(doc["amass_clip"], []).append(doc)
    return dict(sorted(index.items()))


@stage(name="babel_annotations", version="1",
       inputs={"clip": Input("amass_clips"), "babel": Input("babel_index", broadcast=True)},
       output=BABEL_ANNOTATION, expand=True)
def babel_annotations(clip: dict, babel: dict, clip_id: str) -> dict:
    """An annotated AMASS clip's BABEL sequences and segment table (frames from the clip's own fps
    and length), for annotated clips only. Only this table is stored, not another copy of the
    clip's arrays: ``babel_segments`` joins it with ``amass_clips`` again."""
    from stages.readers.babel import segment_table, sequence_from_json

    seqs = babel.get(clip_id)
    if not seqs:
        return {}
    record = ClipRecord.from_record(clip)
    segments, sequences = [], []
    for doc in seqs:
        seq = sequence_from_json(doc)
        segments.extend(segment_table(seq, record.fps, record.frames))
        sequences.append({"sid": seq.sid, "file": seq.file, "kind": seq.kind, "dur": seq.dur, "url": seq.url})
    segments.sort(key=lambda s: (s["start_frame"], s["end_frame"], s["level"], s["file"], s["seg_id"]))
    return {clip_id: {"sequences": sequences, "segments": segments}}


@stage(name="babel_label_index", version="1", inputs={"files": Input("babel_labels")}, output=LABEL_INDEX,
       granularity="global")
def babel_label_index(files) -> dict:
    """BABEL's ``action_label_2_idx.json`` (category -> index by frequency), or {} when absent."""
    from stages.readers.babel import load_label_index

    if not files:
        return {}
    if len(files) != 1:
        raise ValueError(f"babel_labels: expected one action_label_2_idx.json, got {len(files)} files")
    f = files[next(iter(files))]
    return load_label_index(f.read_bytes(), f.rel)


@dataclass(frozen=True)
class SegmentParams:
    subset: Literal["babel60", "babel120", "babel150"] = "babel120"
    require_label: bool = True  # False: also cut the test set's unlabelled segments
    min_frames: int = 1


@stage(name="babel_segments", version="2",
       inputs={"annotation": Input("babel_annotations"), "clip": Input("amass_clips"),
               "labels": Input("babel_label_index", broadcast=True)},
       params=SegmentParams, output=CLIP_SCHEMA, expand=True)
def babel_segments(annotation: dict, clip: dict, labels: dict, params: SegmentParams) -> dict:
    """One clip per labelled segment (action label in the subset + the raw label as a caption) of
    each annotated AMASS clip; the clip's ``source_meta["babel"]`` holds its annotation."""
    from stages.readers.babel import cut_segments

    if not labels:
        raise ValueError("babel_segments needs BABEL's action_label_2_idx.json: set [sources.babel_labels] path")
    record = ClipRecord.from_record(clip)
    record.source_meta = {**record.source_meta, "babel": annotation}
    segments = annotation["segments"]
    cuts = cut_segments(record, segments, labels, subset=params.subset, require_label=params.require_label,
                        min_frames=params.min_frames)
    return {c.clip_id: c.validate().to_record() for c in cuts}
