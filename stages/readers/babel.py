"""BABEL release JSONs (``babel_v1.0_release/*.json``): strict loader, segment table, segment cutting.

Format (shared/docs/sources.md §4.1, checked on the real ``extra_val.json`` and ``test.json``
excerpts): a dict keyed by the babel_sid as a string; each value repeats ``babel_sid`` (int) and
has ``url``, ``feat_p`` (a path under the AMASS root whose first component is a BABEL short name)
and ``dur`` (seconds). Dense files (train/val/test) add ``seq_ann`` and ``frame_ann`` (an object or
null); extra files (extra_train/extra_val) add ``seq_anns`` and ``frame_anns`` (a list of objects,
one per annotator, or null). An annotation is ``{babel_lid, anntr_id, mul_act, labels}``; a label
``{raw_label, proc_label, seg_id, act_cat}`` (``raw_label``/``proc_label`` str or null, ``act_cat``
a list of category strings or null), frame labels also ``start_t``/``end_t`` (seconds, ints or
floats). In test.json every raw_label, proc_label and act_cat is null. Unknown keys are ignored.

* :func:`load_babel_json` validates a whole file into :class:`BabelSequence` s (sorted by sid);
  any violation is a :class:`BabelFormatError` naming the file, the sid, the key path and why.
* :func:`sequence_to_json` / :func:`sequence_from_json` carry a sequence through the engine's stores.
* :func:`amass_rel_path` turns ``feat_p`` into a path under the AMASS root (short name dropped or
  mapped), refusing escapes (:class:`~stages.readers.paths.PathEscapeError`).
* :func:`segment_table` lists every label as a row with its frame range in the AMASS file.
* :func:`cut_segments` cuts a clip record of the AMASS file into one record per labelled segment.
* :func:`load_label_index`, :func:`subset_categories`, :func:`load_featp_fps` read BABEL's
  ``action_recognition/data`` tables (BABEL-60/120/150 are the categories with index < 60/120/150).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from schemas.clip import ClipRecord
from stages.readers.errors import ReaderError
from stages.readers.paths import normalise_relative

__all__ = [
    "BabelFormatError", "BabelLabel", "Annotation", "BabelSequence", "DEFAULT_FOLDERS", "SUBSETS",
    "load_babel_json", "sequence_to_json", "sequence_from_json", "amass_rel_path", "amass_clip_id",
    "segment_table", "time_to_frame", "load_label_index", "subset_categories", "load_featp_fps", "cut_segments",
]

# BABEL short name (first feat_p component) -> AMASS archive top folder (second component);
# sources.md §4.1, counted over the real extra_val.json and test.json [V].
DEFAULT_FOLDERS: dict[str, str] = {
    "ACCAD": "ACCAD", "BMLmovi": "BMLmovi", "BMLrub": "BioMotionLab_NTroje", "CMU": "CMU",
    "DFaust67": "DFaust_67", "EKUT": "EKUT", "EyesJapanDataset": "Eyes_Japan_Dataset", "HumanEva": "HumanEva",
    "KIT": "KIT", "MPIHDM05": "MPI_HDM05", "MPILimits": "MPI_Limits", "MPImosh": "MPI_mosh", "SFU": "SFU",
    "SSMsynced": "SSM_synced", "TCDhandMocap": "TCD_handMocap", "TotalCapture": "TotalCapture",
    "Transitionsmocap": "Transitions_mocap",
}
# Label subsets: categories with index below the bound (sources.md §4.1; BABEL create_dataset.py).
SUBSETS: dict[str, int] = {"babel60": 60, "babel120": 120, "babel150": 150}
DENSE_KEYS = ("seq_ann", "frame_ann")
EXTRA_KEYS = ("seq_anns", "frame_anns")
# Tolerance (in frames) of the floor in fps * t: 100 * 4.27 is 426.99999999999994 in binary, frame 427
# (a real end_t; 161 of 14,143 real times in the samples would lose a frame to a plain floor).
FRAME_EPS = 1e-6
_SEG_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # real seg_ids are uuids; they end up in clip ids


class BabelFormatError(ReaderError):
    """A BABEL JSON file (release file or label/fps table) is malformed; the message says where."""


@dataclass(frozen=True)
class BabelLabel:
    """One label of an annotation; ``start_t``/``end_t`` (seconds) only on frame labels."""

    seg_id: str
    raw_label: str | None
    proc_label: str | None
    act_cat: tuple[str, ...] | None
    start_t: float | None = None
    end_t: float | None = None

    @property
    def labels_missing(self) -> bool:
        """True when raw_label, proc_label and act_cat are all null (test.json withholds them)."""
        return self.raw_label is None and self.proc_label is None and self.act_cat is None


@dataclass(frozen=True)
class Annotation:
    """One annotator's sequence- or frame-level annotation; ``key`` is its place in the entry
    (``frame_ann``, ``seq_anns[2]``)."""

    level: str  # "seq" | "frame"
    babel_lid: str
    anntr_id: str
    mul_act: bool
    labels: tuple[BabelLabel, ...]
    key: str = ""


@dataclass(frozen=True)
class BabelSequence:
    """One entry of a release file; ``kind`` is "dense" (train/val/test) or "extra"."""

    sid: int
    feat_p: str
    dur: float
    url: str
    kind: str
    file: str
    annotations: tuple[Annotation, ...]

    @property
    def has_frame_ann(self) -> bool:
        return any(a.level == "frame" for a in self.annotations)

    def rel_path(self, folder_map: Mapping[str, str] | None = None) -> str:
        """``feat_p`` under the AMASS root (see :func:`amass_rel_path`)."""
        return amass_rel_path(self.feat_p, folder_map, where=f"{self.file}: sid {self.sid}: feat_p")


# -- JSON decoding ------------------------------------------------------------------------------
def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


class _DuplicateKey(Exception):
    pass


def _decode(data: bytes, name: str) -> Any:
    """Strict UTF-8 + JSON; errors name the line and column. NaN/Infinity parse to floats and are
    refused where a number is read (so the message names the key)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"{name}: expected the file's bytes, got {type(data).__name__}")
    data = bytes(data)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise BabelFormatError(f"{name}: line {line} column {col} (byte {exc.start}): invalid UTF-8 "
                               f"({exc.reason})") from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise BabelFormatError(f"{name}: line {exc.lineno} column {exc.colno}: invalid JSON ({exc.msg})") from None
    except _DuplicateKey as exc:
        raise BabelFormatError(f"{name}: duplicate key {exc.args[0]!r} in a JSON object") from None
    except RecursionError:
        raise BabelFormatError(f"{name}: invalid JSON (nested too deeply)") from None
    except ValueError as exc:  # e.g. an integer literal longer than Python's digit limit
        raise BabelFormatError(f"{name}: invalid JSON ({exc})") from None


# -- validation helpers -------------------------------------------------------------------------
class _Where:
    """Builds messages ``<file>: sid <sid>: <path>: <why>``."""

    def __init__(self, name: str, sid: str):
        self.name, self.sid = name, sid

    def error(self, path: str, why: str) -> BabelFormatError:
        return BabelFormatError(f"{self.name}: sid {self.sid}: {path}: {why}")


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return {dict: "an object", list: "a list", str: "a string"}.get(type(value), type(value).__name__)


def _get(obj: dict, key: str, path: str, w: _Where) -> Any:
    if key not in obj:
        raise w.error(f"{path}{key}", f"missing (has: {', '.join(sorted(obj)) or 'nothing'})")
    return obj[key]


def _str(obj: dict, key: str, path: str, w: _Where, nullable: bool = False) -> str | None:
    value = _get(obj, key, path, w)
    if value is None and nullable:
        return None
    if not isinstance(value, str):
        raise w.error(f"{path}{key}", f"expected a string{' or null' if nullable else ''}, got {_kind(value)}")
    return value


def _number(obj: dict, key: str, path: str, w: _Where) -> float:
    value = _get(obj, key, path, w)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise w.error(f"{path}{key}", f"expected a number, got {_kind(value)}")
    if not math.isfinite(value):
        raise w.error(f"{path}{key}", f"{value!r} is not a finite number")
    if value < 0:
        raise w.error(f"{path}{key}", f"{value!r} is negative")
    return float(value)


def _label(obj: Any, path: str, frame: bool, w: _Where) -> BabelLabel:
    if not isinstance(obj, dict):
        raise w.error(path, f"expected a label object, got {_kind(obj)}")
    dot = path + "."
    seg_id = _str(obj, "seg_id", dot, w)
    if not _SEG_ID.fullmatch(seg_id):
        raise w.error(f"{dot}seg_id", f"{seg_id!r} is not an id (letters, digits, '.', '_', '-')")
    raw_label = _str(obj, "raw_label", dot, w, nullable=True)
    proc_label = _str(obj, "proc_label", dot, w, nullable=True)
    act_cat = _get(obj, "act_cat", dot, w)
    if act_cat is not None:
        if not isinstance(act_cat, list):
            raise w.error(f"{dot}act_cat", f"expected a list of strings or null, got {_kind(act_cat)}")
        for i, cat in enumerate(act_cat):
            if not isinstance(cat, str):
                raise w.error(f"{dot}act_cat[{i}]", f"expected a string, got {_kind(cat)}")
        act_cat = tuple(act_cat)
    if not frame:
        return BabelLabel(seg_id, raw_label, proc_label, act_cat)
    start_t = _number(obj, "start_t", dot, w)
    end_t = _number(obj, "end_t", dot, w)
    if start_t > end_t:
        raise w.error(f"{dot}end_t", f"end_t {end_t!r} is before start_t {start_t!r}")
    return BabelLabel(seg_id, raw_label, proc_label, act_cat, start_t, end_t)


def _annotation(obj: Any, path: str, level: str, w: _Where) -> Annotation:
    if not isinstance(obj, dict):
        raise w.error(path, f"expected an annotation object, got {_kind(obj)}")
    dot = path + "."
    babel_lid = _str(obj, "babel_lid", dot, w)
    anntr_id = _str(obj, "anntr_id", dot, w)
    mul_act = _get(obj, "mul_act", dot, w)
    if not isinstance(mul_act, bool):
        raise w.error(f"{dot}mul_act", f"expected true or false, got {_kind(mul_act)}")
    labels = _get(obj, "labels", dot, w)
    if not isinstance(labels, list):
        raise w.error(f"{dot}labels", f"expected a list, got {_kind(labels)}")
    parsed = tuple(_label(lab, f"{dot}labels[{i}]", level == "frame", w) for i, lab in enumerate(labels))
    return Annotation(level, babel_lid, anntr_id, mul_act, parsed, key=path)


def _annotations(entry: dict, kind: str, w: _Where) -> tuple[Annotation, ...]:
    out: list[Annotation] = []
    for key, level in zip(DENSE_KEYS if kind == "dense" else EXTRA_KEYS, ("seq", "frame")):
        value = entry[key]
        if value is None:
            continue
        if kind == "dense":
            out.append(_annotation(value, key, level, w))
            continue
        if not isinstance(value, list):
            raise w.error(key, f"expected a list of annotation objects or null, got {_kind(value)}")
        out.extend(_annotation(a, f"{key}[{i}]", level, w) for i, a in enumerate(value))
    seen: dict[str, str] = {}
    for ann in out:
        for i, lab in enumerate(ann.labels):
            here = f"{ann.key}.labels[{i}].seg_id"
            if lab.seg_id in seen:
                raise w.error(here, f"seg_id {lab.seg_id!r} repeats {seen[lab.seg_id]}")
            seen[lab.seg_id] = here
    return tuple(out)


def _sequence(key: str, entry: Any, name: str) -> BabelSequence:
    w = _Where(name, key)
    if not isinstance(entry, dict):
        raise w.error("(entry)", f"expected an object, got {_kind(entry)}")
    sid = _get(entry, "babel_sid", "", w)
    if isinstance(sid, bool) or not isinstance(sid, int) or sid < 0:
        raise w.error("babel_sid", f"expected a non-negative integer, got {_kind(sid)}")
    if str(sid) != key:
        raise w.error("babel_sid", f"{sid} does not match the entry's key {key!r}")
    feat_p = _str(entry, "feat_p", "", w)
    url = _str(entry, "url", "", w)
    dur = _number(entry, "dur", "", w)
    dense = [k for k in DENSE_KEYS if k in entry]
    extra = [k for k in EXTRA_KEYS if k in entry]
    if dense and extra:
        raise w.error(", ".join(dense + extra),
                      "has both dense (seq_ann/frame_ann) and extra (seq_anns/frame_anns) keys")
    kind = "extra" if extra else "dense"
    for k in EXTRA_KEYS if extra else DENSE_KEYS:
        _get(entry, k, "", w)
    return BabelSequence(sid=sid, feat_p=feat_p, dur=dur, url=url, kind=kind, file=name,
                         annotations=_annotations(entry, kind, w))


def load_babel_json(data: bytes, name: str) -> list[BabelSequence]:
    """Every sequence of one release file, validated as a whole, sorted by sid.

    A file mixing dense and extra entries is refused (each real file is one or the other)."""
    doc = _decode(data, name)
    if not isinstance(doc, dict):
        raise BabelFormatError(f"{name}: expected a JSON object keyed by babel_sid, got {_kind(doc)}")
    sequences = [_sequence(key, entry, name) for key, entry in doc.items()]
    kinds = {s.kind for s in sequences}
    if len(kinds) > 1:
        first = {k: next(s.sid for s in sequences if s.kind == k) for k in sorted(kinds)}
        raise BabelFormatError(f"{name}: mixes dense entries (e.g. sid {first['dense']}) and extra entries "
                               f"(e.g. sid {first['extra']})")
    return sorted(sequences, key=lambda s: s.sid)


def sequence_to_json(seq: BabelSequence) -> dict[str, Any]:
    """``seq`` as plain JSON (for the engine's stores); :func:`sequence_from_json` inverts it."""
    return {"sid": seq.sid, "feat_p": seq.feat_p, "dur": seq.dur, "url": seq.url, "kind": seq.kind, "file": seq.file,
            "annotations": [{"level": a.level, "babel_lid": a.babel_lid, "anntr_id": a.anntr_id, "mul_act": a.mul_act,
                             "key": a.key, "labels": [_label_to_json(lab) for lab in a.labels]}
                            for a in seq.annotations]}


def _label_to_json(lab: BabelLabel) -> dict[str, Any]:
    return {"seg_id": lab.seg_id, "raw_label": lab.raw_label, "proc_label": lab.proc_label,
            "act_cat": list(lab.act_cat) if lab.act_cat is not None else None, "start_t": lab.start_t,
            "end_t": lab.end_t}


def sequence_from_json(doc: Mapping[str, Any]) -> BabelSequence:
    """The :class:`BabelSequence` of a :func:`sequence_to_json` document (other keys ignored)."""
    try:
        annotations = tuple(
            Annotation(a["level"], a["babel_lid"], a["anntr_id"], a["mul_act"],
                       tuple(BabelLabel(lab["seg_id"], lab["raw_label"], lab["proc_label"],
                                        tuple(lab["act_cat"]) if lab["act_cat"] is not None else None,
                                        lab["start_t"], lab["end_t"]) for lab in a["labels"]), key=a["key"])
            for a in doc["annotations"])
        return BabelSequence(sid=doc["sid"], feat_p=doc["feat_p"], dur=doc["dur"], url=doc["url"], kind=doc["kind"],
                             file=doc["file"], annotations=annotations)
    except (KeyError, TypeError) as exc:
        raise BabelFormatError(f"not a BABEL sequence document ({type(exc).__name__}: {exc})") from None


# -- paths --------------------------------------------------------------------------------------
def amass_rel_path(feat_p: str, folder_map: Mapping[str, str] | None = None, where: str = "") -> str:
    """``feat_p`` as a path under the AMASS root.

    BABEL's ``feat_p`` is ``<short name>/<AMASS folder>/<subject>/<file>.npz``. By default the short
    name is dropped ("CMU/CMU/141/141_05_poses.npz" -> "CMU/141/141_05_poses.npz"). ``folder_map``
    {short name: folder} replaces the short name *and* the AMASS folder with ``folder`` (which may
    have several components), for AMASS trees laid out differently (e.g. newer downloads name
    BioMotionLab_NTroje "BMLrub": {"BMLrub": "BMLrub"}); short names not in it are dropped. A known
    short name (``DEFAULT_FOLDERS``) must be followed by its AMASS folder. Absolute, backslash and
    ``..`` paths raise ``PathEscapeError``."""
    where = where or "feat_p"
    rel = normalise_relative(feat_p, where)
    parts = rel.split("/")
    if len(parts) < 3:
        raise BabelFormatError(f"{where}: {feat_p!r} is not <short name>/<AMASS folder>/.../<file>")
    short, folder = parts[0], parts[1]
    expected = DEFAULT_FOLDERS.get(short)
    if expected is not None and folder != expected:
        raise BabelFormatError(f"{where}: {feat_p!r}: BABEL short name {short!r} is followed by {folder!r}, "
                               f"expected the AMASS folder {expected!r}")
    if folder_map is not None and short in folder_map:
        return normalise_relative(f"{normalise_relative(folder_map[short], f'{where} (folder_map[{short!r}])')}/"
                                  + "/".join(parts[2:]), where)
    return "/".join(parts[1:])


def amass_clip_id(rel: str) -> str:
    """The AMASS clip id: the root-relative path without ``.npz``."""
    return rel[: -len(".npz")] if rel.endswith(".npz") else rel


# -- segments -----------------------------------------------------------------------------------
def time_to_frame(t: float, fps: float) -> int:
    """⌊fps·t⌋ (sources.md §4.1), tolerant of binary rounding by ``FRAME_EPS`` of a frame."""
    return int(math.floor(fps * t + FRAME_EPS))


def _row(seq: BabelSequence, ann: Annotation, lab: BabelLabel, level: str, source: str, start_t: float,
         end_t: float, fps: float, n_frames: int) -> dict[str, Any]:
    start, end = min(start_t, seq.dur), min(end_t, seq.dur)
    return {"sid": seq.sid, "seg_id": lab.seg_id, "level": level, "source": source, "annotator": ann.anntr_id,
            "babel_lid": ann.babel_lid, "file": seq.file, "start_t": start, "end_t": end, "end_t_raw": end_t,
            "clamped": end_t > seq.dur, "start_frame": min(time_to_frame(start, fps), n_frames),
            "end_frame": min(time_to_frame(end, fps), n_frames), "raw_label": lab.raw_label,
            "proc_label": lab.proc_label, "act_cat": list(lab.act_cat) if lab.act_cat is not None else None,
            "labels_missing": lab.labels_missing}


def segment_table(seq: BabelSequence, fps: float, n_frames: int) -> list[dict[str, Any]]:
    """Every label of every annotation of ``seq`` as a row (see the keys below).

    ``fps`` is the AMASS file's own rate (``featp_2_fps.json`` / ``mocap_framerate``), ``n_frames``
    its length. Rows: frame labels (``level`` "frame", ``source`` "frame_ann") with their times;
    sequence labels (``level`` "seq", ``source`` "seq_ann") over [0, dur]; and, when the sequence
    has no frame annotation (frame_ann/frame_anns null), each sequence label again as a frame-level
    row over [0, dur] with ``source`` "seq_fallback" (BABEL create_dataset.py). Times past ``dur``
    are clamped (``end_t_raw`` keeps the file's value, ``clamped`` true); frames are
    ⌊fps·t⌋ clipped to ``n_frames``. Overlaps are kept. Keys: sid, seg_id, level, source,
    annotator, babel_lid, file, start_t, end_t, end_t_raw, clamped, start_frame, end_frame,
    raw_label, proc_label, act_cat, labels_missing. Sorted by (start_frame, end_frame, level, seg_id)."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"{seq.file}: sid {seq.sid}: fps must be a positive finite number, got {fps!r}")
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 0:
        raise ValueError(f"{seq.file}: sid {seq.sid}: n_frames must be a non-negative int, got {n_frames!r}")
    fps, n_frames = float(fps), int(n_frames)
    fallback = not seq.has_frame_ann
    rows = []
    for ann in seq.annotations:
        for lab in ann.labels:
            if ann.level == "frame":
                rows.append(_row(seq, ann, lab, "frame", "frame_ann", lab.start_t, lab.end_t, fps, n_frames))
                continue
            rows.append(_row(seq, ann, lab, "seq", "seq_ann", 0.0, seq.dur, fps, n_frames))
            if fallback:
                rows.append(_row(seq, ann, lab, "frame", "seq_fallback", 0.0, seq.dur, fps, n_frames))
    return sorted(rows, key=lambda r: (r["start_frame"], r["end_frame"], r["level"], r["seg_id"]))


# -- label and fps tables -----------------------------------------------------------------------
def load_label_index(data: bytes, name: str) -> dict[str, int]:
    """``action_label_2_idx.json``: category -> index (0..N-1, each once), in index order."""
    doc = _decode(data, name)
    if not isinstance(doc, dict) or not doc:
        raise BabelFormatError(f"{name}: expected a non-empty JSON object category -> index, got {_kind(doc)}")
    owner: dict[int, str] = {}
    for cat, idx in doc.items():
        if isinstance(idx, bool) or not isinstance(idx, int):
            raise BabelFormatError(f"{name}: key {cat!r}: expected an integer index, got {_kind(idx)}")
        if idx in owner:
            raise BabelFormatError(f"{name}: key {cat!r}: index {idx} is also {owner[idx]!r}")
        owner[idx] = cat
    if sorted(owner) != list(range(len(owner))):
        missing = sorted(set(range(len(owner))) - set(owner))
        raise BabelFormatError(f"{name}: indices must be 0..{len(owner) - 1}; missing {missing[:5]}")
    return {owner[i]: i for i in range(len(owner))}


def subset_categories(index: Mapping[str, int], subset: str) -> dict[str, int]:
    """The categories of ``subset`` ("babel60", "babel120", "babel150"): index below 60/120/150."""
    if subset not in SUBSETS:
        raise ValueError(f"unknown BABEL subset {subset!r} (choose from {', '.join(SUBSETS)})")
    return {cat: idx for cat, idx in sorted(index.items(), key=lambda kv: kv[1]) if idx < SUBSETS[subset]}


def load_featp_fps(data: bytes, name: str) -> dict[str, float]:
    """``featp_2_fps.json``: feat_p -> the AMASS file's frame rate (positive, finite; some are
    float32-rounded, e.g. 120.00004577636719, so never compare them exactly)."""
    doc = _decode(data, name)
    if not isinstance(doc, dict):
        raise BabelFormatError(f"{name}: expected a JSON object feat_p -> fps, got {_kind(doc)}")
    out: dict[str, float] = {}
    for feat_p, fps in doc.items():
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
            raise BabelFormatError(f"{name}: key {feat_p!r}: expected a positive frame rate, got {_kind(fps)}")
        out[feat_p] = float(fps)
    return out


# -- cutting ------------------------------------------------------------------------------------
def _check_rate(record: ClipRecord, row: dict[str, Any]) -> None:
    """Refuse a table built at another frame rate than the record's (one frame of slack)."""
    start_ok = abs(row["start_frame"] - record.fps * row["start_t"]) <= 1 + FRAME_EPS
    end_ok = row["end_frame"] <= record.fps * row["end_t"] + 1 + FRAME_EPS
    if not (start_ok and end_ok):
        raise ValueError(f"{record.clip_id}: segment {row['seg_id']} frames [{row['start_frame']}, "
                         f"{row['end_frame']}) do not match {row['start_t']}-{row['end_t']} s at the record's "
                         f"{record.fps} fps; build the segment table with the record's frame rate")


_SAME_SEGMENT = ("start_frame", "end_frame", "raw_label", "proc_label", "act_cat")


def _unique_frame_rows(record: ClipRecord, segments: Iterable[dict[str, Any]]):
    """Frame-level rows sorted by (start_frame, end_frame, seg_id, file), one per seg_id: a seg_id
    repeated with the same frames and labels (the same sequence in two files) is kept once and
    the other files listed; repeated with different content it is an error."""
    rows = sorted((r for r in segments if r["level"] == "frame"),
                  key=lambda r: (r["start_frame"], r["end_frame"], r["seg_id"], r["file"]))
    first: dict[str, dict[str, Any]] = {}
    also_in: dict[str, list[str]] = {}
    unique = []
    for row in rows:
        seen = first.get(row["seg_id"])
        if seen is None:
            first[row["seg_id"]] = row
            unique.append(row)
        elif all(seen[k] == row[k] for k in _SAME_SEGMENT):
            also_in.setdefault(row["seg_id"], []).append(row["file"])
        else:
            raise ValueError(f"{record.clip_id}: segment {row['seg_id']} appears twice with different content "
                             f"({seen['file']} and {row['file']})")
    return unique, also_in


def cut_segments(record: ClipRecord, segments: Iterable[dict[str, Any]], label_index: Mapping[str, int],
                 subset: str = "babel120", require_label: bool = True, min_frames: int = 1) -> list[ClipRecord]:
    """One record per frame-level segment (``frame_ann`` and ``seq_fallback`` rows of
    :func:`segment_table`) of the AMASS clip ``record``.

    Label rule: of the segment's ``act_cat`` categories in ``subset``, the one with the lowest index
    (the most frequent in BABEL) becomes the label ``{"space": subset, "id": index, "name": cat}``;
    all categories are kept in ``source_meta["babel"]``. (BABEL's create_dataset.py instead makes
    one sample per category.) Segments with no category in the subset are skipped, or with
    ``require_label=False`` cut with ``labels`` []. Segments shorter than ``min_frames`` are
    skipped. The caption is the raw label over the clip. Frames are source-file frames; the record
    may hold a part of the file (``provenance.frame_range``), segments are clipped to it. A seg_id
    found twice with the same content (one sequence in two files) is cut once.
    """
    cats = subset_categories(label_index, subset)
    start0 = int((record.provenance.get("frame_range") or [0])[0])
    stop0 = start0 + record.frames
    rows, also_in = _unique_frame_rows(record, segments)
    out: list[ClipRecord] = []
    for row in rows:
        in_subset = sorted((cats[c], c) for c in set(row["act_cat"] or ()) if c in cats)
        if not in_subset and require_label:
            continue
        start, end = max(row["start_frame"], start0), min(row["end_frame"], stop0)
        if end - start < max(min_frames, 1):
            continue
        _check_rate(record, row)
        window = slice(start - start0, end - start0)
        seconds = (end - start) / record.fps
        meta = dict(record.source_meta)
        meta["babel"] = {"sid": row["sid"], "seg_id": row["seg_id"], "file": row["file"], "source": row["source"],
                         "annotator": row["annotator"], "babel_lid": row["babel_lid"],
                         "start_t": row["start_t"], "end_t": row["end_t"], "end_t_raw": row["end_t_raw"],
                         "clamped": row["clamped"], "frame_range": [start, end], "raw_label": row["raw_label"],
                         "proc_label": row["proc_label"], "act_cat": row["act_cat"],
                         "subset_categories": [c for _, c in in_subset], "labels_missing": row["labels_missing"],
                         "also_in": also_in.get(row["seg_id"], [])}
        notes = list(record.provenance.get("notes", []))
        notes.append(f"BABEL segment {row['seg_id']} of sid {row['sid']} ({row['file']}, {row['source']}): "
                     f"source frames [{start}, {end})")
        clip = ClipRecord(
            clip_id=f"{record.clip_id}#{row['seg_id']}", source=record.source, fps=record.fps, skeleton=record.skeleton,
            joints=np.ascontiguousarray(record.joints[:, window]), valid=np.ascontiguousarray(record.valid[:, window]),
            frame=record.frame, source_meta=meta,
            labels=[{"space": subset, "id": in_subset[0][0], "name": in_subset[0][1]}] if in_subset else [],
            captions=[{"text": row["raw_label"], "start": 0.0, "end": seconds}] if row["raw_label"] else [],
            provenance={**record.provenance, "frame_range": [start, end], "notes": notes},
            rotations=None if record.rotations is None else np.ascontiguousarray(record.rotations[:, window]),
            root=None if record.root is None else np.ascontiguousarray(record.root[:, window]),
            channels={k: np.ascontiguousarray(v[:, window]) for k, v in sorted(record.channels.items())},
            rotation_skeleton=record.rotation_skeleton)
        out.append(clip.validate())
    return out
