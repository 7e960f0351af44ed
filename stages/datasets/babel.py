"""BABEL: release JSONs over AMASS -> segment tables on the AMASS clips -> labelled segment clips.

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

from dataclasses import dataclass, field
from typing import Literal

from pipeline import Input, Source, SourceFile, stage
from schemas.babel import BABEL_ANNOTATION, BABEL_INDEX, BABEL_SEQUENCE, LABEL_INDEX
from schemas.clip import CLIP_SCHEMA, ClipRecord
from stages.datasets import Dataset, Synth, release_id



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


DATASET = Dataset(
    name="babel", title="BABEL (release JSONs over AMASS)",
    sources=(Source("babel", pattern="{train,val,test,extra_train,extra_val}.json", optional=True),
             Source("babel_labels", pattern="action_label_2_idx.json", clip_id=release_id, optional=True,
                    supplementary=True)),
    stages=(babel_sequences, babel_sequence, babel_index, babel_annotations, babel_label_index, babel_segments),
    synth=Synth(write="stages.synth.datasets:write_babel", seed_slot=4, needs=("amass",), release_by="amass"),
    example_paths={"babel": "raw/babel/babel_v1.0_release", "babel_labels": "raw/babel"},
    docs=("docs/sources.md", "BABEL"),
)
