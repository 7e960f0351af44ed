"""HumanML3D's own files as a source: ``index.csv``, ``texts/*.txt`` and the split lists, plus the
crop / trim / mirror steps of its ``raw_pose_processing`` notebook.

Facts (shared/docs/humanml3d_t2mgpt.md §1.1, §2, §4.3-4.4; sources.md §4.2, §6.7; upstream
EricGuo5513/HumanML3D at 9176e8fb, ``raw_pose_processing.ipynb``, ``index.csv``, README):

* ``index.csv``: header ``source_path,start_frame,end_frame,new_name``; 14,616 rows naming
  ``./pose_data/<AMASS dataset>/.../<name>.npy`` (AMASS joints at ~20 fps) or
  ``./pose_data/humanact12/humanact12/<NAME>.npy`` (1,191 rows, ``end_frame`` -1, unused).
* AMASS -> pose_data: every ``int(fps / 20)``-th frame from 0, then (x, y, z) -> (x, z, y).
* pose_data -> joints (not HumanAct12): drop a per-dataset lead-in, slice ``[start:end]`` (20-fps
  frames after the trim, Python slice semantics), negate x. HumanAct12 arrays are used unchanged.
* Mirror ``M<id>``: x negated and HumanML3D's left/right joint lists swapped.
* Texts: one ``caption#tokens#start#end`` line per annotation; ``0.0#0.0`` is the whole clip.
* Splits: one id per line; ``train_val`` = train + val, ``all`` = train + val + test; an id and its
  ``M`` copy are always in the same split.

Paths from ``index.csv`` are checked with ``stages.readers.paths`` and never opened here: a row
whose path escapes is returned with ``error`` set, so the DAG quarantines that row alone.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, replace

import numpy as np

from stages.readers.errors import ReaderError
from stages.readers.humanact12 import HumanAct12NameError, parse_name
from stages.readers.paths import PathEscapeError, normalise_relative

SOURCE_AMASS = "amass"
SOURCE_HUMANACT12 = "humanact12"
MIRROR_PREFIX = "M"
INDEX_HEADER = ("source_path", "start_frame", "end_frame", "new_name")
POSE_DATA = "pose_data"
HUMANACT12_DATASET = "humanact12"

# raw_pose_processing.ipynb: `ex_fps = 20`, `down_sample = int(fps / ex_fps)` (humanml3d_t2mgpt.md §2.1.3).
TARGET_FPS = 20
# raw_pose_processing.ipynb, segment cell: leading seconds dropped before the index.csv crop
# (humanml3d_t2mgpt.md §2.2.1; sources.md §4.2 step 4). Keyed by the AMASS dataset folder.
LEAD_IN_TRIM_SECONDS: dict[str, float] = {
    "Eyes_Japan_Dataset": 3, "MPI_HDM05": 3, "TotalCapture": 1, "MPI_Limits": 1, "Transitions_mocap": 0.5,
}
# raw_pose_processing.ipynb `swap_left_right` (humanml3d_t2mgpt.md §1.1, sources.md §6.7). The hand
# lists pair the t2m hand chains by position (left index1-3 <-> right pinky1-3, ...), not by name.
BODY_RIGHT = (2, 5, 8, 11, 14, 17, 19, 21)
BODY_LEFT = (1, 4, 7, 10, 13, 16, 18, 20)
HAND_LEFT = (22, 23, 24, 34, 35, 36, 25, 26, 27, 31, 32, 33, 28, 29, 30)
HAND_RIGHT = (43, 44, 45, 46, 47, 48, 40, 41, 42, 37, 38, 39, 49, 50, 51)

_INT = re.compile(r"-?[0-9]+")
_MAX_INT_DIGITS = 12
_NEW_NAME = re.compile(r"([0-9]+)\.npy")
_CLIP_ID = re.compile(r"M?[0-9]+")
_TIME = re.compile(r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)",
                   re.IGNORECASE)
_TOKEN = re.compile(r"[^/\s]+/[^/\s]+")


class HumanML3DFormatError(ReaderError):
    """A HumanML3D file (index.csv, a text file, a split list) is malformed, or a row cannot be
    cropped; the message names the file, the line and the reason."""


class _UnusableRow(Exception):
    """An index row whose path cannot be used; becomes ``IndexRow.error``."""


# -- index.csv --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IndexRow:
    """One ``index.csv`` row. ``source_path``, ``start_frame`` and ``end_frame`` are as written;
    ``new_name`` has no ``.npy``. When ``error`` is set the path is unusable (escapes the root, not
    under ``pose_data/``, ...) and ``dataset``/``source``/``source_clip_id`` may be None."""

    line: int
    source_path: str
    dataset: str | None
    source: str | None
    source_clip_id: str | None
    start_frame: int
    end_frame: int
    new_name: str
    error: str | None = None


def _decode(data: bytes, name: str) -> str:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise HumanML3DFormatError(f"{name}: line {line}: not UTF-8 (byte offset {exc.start})") from None
    return text[1:] if text.startswith("\ufeff") else text


def _map_source(path: str, where: str) -> tuple[str, str, str]:
    """(dataset, source, source_clip_id) of an index path; PathEscapeError or _UnusableRow if unusable."""
    if any(ord(c) < 32 or ord(c) == 127 for c in path):
        raise _UnusableRow(f"{where}: path {path!r} contains a control character")
    rel = normalise_relative(path, where)
    parts = rel.split("/")
    if parts[0] != POSE_DATA or len(parts) < 3:
        raise _UnusableRow(f"{where}: path {path!r} is not pose_data/<dataset>/.../<name>.npy")
    if not parts[-1].endswith(".npy") or parts[-1] == ".npy":
        raise _UnusableRow(f"{where}: path {path!r} does not name a .npy file")
    dataset = parts[1]
    if dataset == HUMANACT12_DATASET:
        try:
            parse_name(parts[-1])
        except HumanAct12NameError as exc:
            raise _UnusableRow(f"{where}: {exc}") from None
        # Our raw HumanAct12 reader names a clip by its file name without the extension.
        return dataset, SOURCE_HUMANACT12, parts[-1][: -len(".npy")]
    # Our AMASS clip id: the path relative to the AMASS root without ".npz"; pose_data mirrors
    # that tree with ".npy" (raw_pose_processing: save_path = path.replace(amass_data, pose_data)).
    return dataset, SOURCE_AMASS, "/".join(parts[1:])[: -len(".npy")]


def parse_index_csv(data: bytes, name: str) -> list[IndexRow]:
    """Parse ``index.csv`` (UTF-8, optional BOM, LF or CRLF, CSV quoting allowed, blank lines
    skipped as pandas does) into rows in file order.

    Structural damage raises ``HumanML3DFormatError`` naming ``name`` and the line: a wrong header,
    a row without exactly 4 fields, a frame that is not an integer, a ``new_name`` that is not
    ``<digits>.npy``, a duplicate ``new_name``. A row whose path is unusable (escapes the root, is
    not ``pose_data/<dataset>/.../<name>.npy``, names a malformed HumanAct12 file) or whose crop is
    empty whatever the clip length (``0 <= end_frame <= start_frame``, AMASS rows) is returned
    with ``error`` set; its path is never opened."""
    reader = csv.reader(io.StringIO(_decode(data, name), newline=""), strict=True)
    rows: list[IndexRow] = []
    seen: dict[str, int] = {}
    header_done = False
    while True:
        line = reader.line_num + 1
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise HumanML3DFormatError(f"{name}: line {line}: malformed CSV ({exc})") from None
        if not fields or fields == [""]:
            continue
        if not header_done:
            if tuple(fields) != INDEX_HEADER:
                raise HumanML3DFormatError(f"{name}: line {line}: header is {','.join(fields)!r}, expected "
                                           f"{','.join(INDEX_HEADER)!r}")
            header_done = True
            continue
        if len(fields) != len(INDEX_HEADER):
            raise HumanML3DFormatError(f"{name}: line {line}: expected 4 fields ({','.join(INDEX_HEADER)}), "
                                       f"got {len(fields)}")
        source_path, start_text, end_text, new_name_text = fields
        for what, text in (("start_frame", start_text), ("end_frame", end_text)):
            if not _INT.fullmatch(text):
                raise HumanML3DFormatError(f"{name}: line {line}: {what} {text!r} is not an integer")
            if len(text) > _MAX_INT_DIGITS:
                raise HumanML3DFormatError(f"{name}: line {line}: {what} {text[:20]}... is out of range")
        m = _NEW_NAME.fullmatch(new_name_text)
        if m is None:
            raise HumanML3DFormatError(f"{name}: line {line}: new_name {new_name_text!r} is not <digits>.npy "
                                       f"(e.g. 000000.npy)")
        new_name = m.group(1)
        if new_name in seen:
            raise HumanML3DFormatError(f"{name}: line {line}: new_name {new_name_text!r} already used on line "
                                       f"{seen[new_name]}")
        seen[new_name] = line
        start, end = int(start_text), int(end_text)
        where = f"{name}: line {line}: source_path"
        dataset = source = clip_id = error = None
        try:
            dataset, source, clip_id = _map_source(source_path, where)
        except (PathEscapeError, _UnusableRow) as exc:
            error = str(exc)
        if error is None and source == SOURCE_AMASS and 0 <= end <= start:
            error = f"{name}: line {line}: crop [{start}:{end}] is empty whatever the clip length"
        rows.append(IndexRow(line=line, source_path=source_path, dataset=dataset, source=source,
                             source_clip_id=clip_id, start_frame=start, end_frame=end, new_name=new_name,
                             error=error))
    if not header_done:
        raise HumanML3DFormatError(f"{name}: line 1: empty file (expected the header {','.join(INDEX_HEADER)!r})")
    return rows


# -- AMASS -> pose_data -> joints -------------------------------------------------------------------
def downsample_step(fps_raw: float, where: str = "mocap_framerate") -> int:
    """HumanML3D's frame step ``int(fps_raw / 20)``, quirks included: 120 -> 6, 250 -> 12 (20.8
    fps), 59.9999885559082 -> 2 (30 fps), 50 -> 2 (25 fps). Below 20 fps (step 0) is an error."""
    try:
        fps = float(fps_raw)
    except (TypeError, ValueError):
        raise HumanML3DFormatError(f"{where}: frame rate {fps_raw!r} is not a number") from None
    if not math.isfinite(fps) or fps < TARGET_FPS:
        raise HumanML3DFormatError(f"{where}: frame rate {fps_raw!r} is below {TARGET_FPS} fps or not finite; "
                                   f"HumanML3D's step int(fps / {TARGET_FPS}) would be 0")
    return int(fps / TARGET_FPS)


def pose_data_fps(fps_raw: float, where: str = "mocap_framerate") -> float:
    """The real rate of pose_data frames: ``fps_raw / downsample_step(fps_raw)`` (e.g. 250 -> 20.83)."""
    return float(fps_raw) / downsample_step(fps_raw, where)


def lead_in_frames(dataset: str) -> int:
    """Frames dropped at the start of a pose_data clip of ``dataset`` before the crop (0 if none)."""
    return int(LEAD_IN_TRIM_SECONDS.get(dataset, 0) * TARGET_FPS)


def _check_pose(arr: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ValueError(f"{what}: expected a (T, J, 3) array, got shape {arr.shape}")
    return arr


def amass_pose_data(joints_zup: np.ndarray, fps_raw: float) -> np.ndarray:
    """pose_data joints from AMASS joints (T, J, 3) in the z-up world: every ``downsample_step``-th
    frame from frame 0, then (x, y, z) -> (x, z, y), as ``amass_to_pose`` does (it subsamples the
    poses before forward kinematics, which is the same per frame; its ``np.dot`` with a permutation
    matrix is exact). The axis change alone is a reflection; ``crop_index_row`` negates x after."""
    joints_zup = _check_pose(joints_zup, "amass_pose_data")
    return joints_zup[:: downsample_step(fps_raw)][..., [0, 2, 1]]


def _row_where(row: IndexRow) -> str:
    return f"index.csv line {row.line} ({row.new_name}, {row.source_path!r})"


def crop_frame_range(row: IndexRow, frames: int) -> tuple[int, int]:
    """``[first, stop)`` in the pose_data timeline (before the lead-in trim) that ``crop_index_row``
    keeps from a clip of ``frames`` frames; (0, frames) for HumanAct12. For provenance."""
    if row.error is not None:
        raise HumanML3DFormatError(f"{_row_where(row)}: unusable row: {row.error}")
    if row.source == SOURCE_HUMANACT12:
        return 0, frames
    lead = min(lead_in_frames(row.dataset or ""), frames)
    first, stop, _ = slice(row.start_frame, row.end_frame).indices(frames - lead)
    return lead + first, lead + max(first, stop)


def crop_index_row(pose: np.ndarray, row: IndexRow) -> np.ndarray:
    """The ``joints/<new_name>.npy`` array of ``row`` from its pose_data array (T, J, 3).

    AMASS rows: drop the dataset's lead-in (``lead_in_frames``), take ``[start_frame:end_frame]``
    with Python slice semantics as the notebook does (an end past the clip is cut short, a negative
    index counts from the end, so ``end_frame`` -1 drops the last frame), then negate x. HumanAct12
    rows: a copy of the array, unchanged. The notebook would save an empty crop (start at or past
    the trimmed length, or end before start) and fail later; here an empty result raises
    ``HumanML3DFormatError``. An error row raises too."""
    pose = _check_pose(pose, _row_where(row))
    if row.error is not None:
        raise HumanML3DFormatError(f"{_row_where(row)}: unusable row: {row.error}")
    if row.source == SOURCE_HUMANACT12:
        return pose.copy()
    lead = lead_in_frames(row.dataset or "")
    out = pose[lead:][row.start_frame:row.end_frame].copy()
    if out.shape[0] == 0:
        raise HumanML3DFormatError(
            f"{_row_where(row)}: crop [{row.start_frame}:{row.end_frame}] of a {pose.shape[0]}-frame clip "
            f"({max(pose.shape[0] - lead, 0)} frames after the {lead}-frame lead-in trim) is empty")
    out[..., 0] *= -1
    return out


# SMPL-24's hand joints (left 22, right 23), which the reference's lists leave out.
SMPL24_HANDS = ((23, 22),)


def mirror_permutation(num_joints: int, mode: str = "reference") -> tuple[int, ...]:
    """``perm`` with ``mirrored[:, j] = joints[:, perm[j]]`` (before the x negation), from
    HumanML3D's lists: the body lists for 22 joints, body and hand lists for 52 (SMPL-H).

    24 joints (SMPL, e.g. HumanAct12): ``mode="reference"`` leaves the two hand joints unswapped,
    as the reference's ``swap_left_right`` does (its hand lists apply only above 24 joints), so
    the mirrored left hand is the original left hand with x negated; ``mode="fixed"`` swaps them.
    """
    if mode not in ("reference", "fixed"):
        raise ValueError(f"mirror_joints: mode must be 'reference' or 'fixed', got {mode!r}")
    if num_joints not in (22, 24, 52):
        raise ValueError(f"mirror_joints: HumanML3D's swap lists fit 22 (t2m), 24 (SMPL) or 52 (SMPL-H) joints, "
                         f"got {num_joints}; for 23 or 25-51 joints the reference fails or swaps the wrong "
                         f"joints, for SMPL-X's 55 it swaps the wrong joints")
    perm = list(range(num_joints))
    pairs = list(zip(BODY_RIGHT, BODY_LEFT))
    if num_joints > 24:  # the reference's own condition
        pairs += list(zip(HAND_RIGHT, HAND_LEFT))
    elif num_joints == 24 and mode == "fixed":
        pairs += list(SMPL24_HANDS)
    for right, left in pairs:
        perm[right], perm[left] = left, right
    return tuple(perm)


def mirror_joints(joints: np.ndarray, mode: str = "reference") -> np.ndarray:
    """HumanML3D's ``swap_left_right``: x negated and the left/right joints swapped. ``joints`` is
    (T, J, 3) or (P, T, J, 3) with J = 22, 24 or 52 (see :func:`mirror_permutation` for 24 and
    ``mode``); a new array is returned. An involution."""
    joints = np.asarray(joints)
    if joints.ndim not in (3, 4) or joints.shape[-1] != 3:
        raise ValueError(f"mirror_joints: expected (T, J, 3) or (P, T, J, 3), got shape {joints.shape}")
    out = joints[..., list(mirror_permutation(joints.shape[-2], mode)), :]
    out[..., 0] *= -1
    return out


def mirror_id(clip_id: str) -> str:
    """The id of the mirrored copy: ``000123`` -> ``M000123``."""
    return MIRROR_PREFIX + clip_id


# -- texts ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TextLine:
    """One annotation: the caption, spaCy tokens ``word/POS``, start and end in seconds (NaN read
    as 0.0; ``0.0, 0.0`` means the whole clip)."""

    caption: str
    tokens: list[str]
    start: float
    end: float


def _time(text: str, what: str, where: str) -> float:
    if not _TIME.fullmatch(text):
        raise HumanML3DFormatError(f"{where}: {what} {text!r} is not a number")
    value = float(text)
    if math.isnan(value):
        return 0.0  # text-to-motion / T2M-GPT loaders: NaN -> 0.0
    if not math.isfinite(value) or value < 0:
        raise HumanML3DFormatError(f"{where}: {what} {text!r} must be a finite number of seconds >= 0")
    return value


def _lines(text: str) -> list[str]:
    """Lines as Python's universal-newline text mode splits them (the loaders' ``readlines``)."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def parse_text_file(data: bytes, name: str) -> list[TextLine]:
    """Parse a ``texts/<id>.txt`` file: one ``caption#tokens#start#end`` line per annotation.

    Each line is stripped as the loaders do; blank lines are skipped (the loaders would fail on
    them). The line is split on its last three ``#``: tokens (``word/POS``, non-alphabetic words
    dropped by text_process.py) and times never contain ``#``, so a caption that does survives
    (the loaders' left split would fail on it). Tokens are separated by single spaces; an empty
    tokens field gives no tokens. NaN times are 0.0. Malformed lines (fewer than 4 fields, an
    empty caption, a token that is not ``word/POS``, a time that is not a finite number >= 0,
    end < start other than ``0.0#0.0``) raise ``HumanML3DFormatError`` with the line number."""
    out: list[TextLine] = []
    for number, raw in enumerate(_lines(_decode(data, name)), start=1):
        line = raw.strip()
        if not line:
            continue
        where = f"{name}: line {number}"
        fields = line.rsplit("#", 3)
        if len(fields) != 4:
            raise HumanML3DFormatError(f"{where}: expected caption#tokens#start#end, got {len(fields)} field(s)")
        caption, tokens_text, start_text, end_text = fields
        if not caption.strip():
            raise HumanML3DFormatError(f"{where}: empty caption")
        tokens = tokens_text.split(" ") if tokens_text else []
        for token in tokens:
            if not _TOKEN.fullmatch(token):
                raise HumanML3DFormatError(f"{where}: token {token!r} is not word/POS")
        start, end = _time(start_text, "start", where), _time(end_text, "end", where)
        if end < start:
            raise HumanML3DFormatError(f"{where}: end {end_text} is before start {start_text}")
        out.append(TextLine(caption=caption, tokens=tokens, start=start, end=end))
    return out


def format_text_line(line: TextLine) -> str:
    """The file form of ``line`` (no newline), as text_process.py writes it (``%s`` of each field)."""
    return f"{line.caption}#{' '.join(line.tokens)}#{line.start!r}#{line.end!r}"


def to_captions(lines: list[TextLine]) -> list[dict[str, object]]:
    """``ClipRecord.captions``: ``{"text", "start", "end"}`` in seconds. ``start == end == 0.0``
    keeps HumanML3D's meaning, the whole clip; other pairs are a sub-range (the loaders take frames
    ``int(start * 20):int(end * 20)``). Tokens are not kept here."""
    return [{"text": line.caption, "start": float(line.start), "end": float(line.end)} for line in lines]


# Whole words, longest alternatives first; the compound spellings of "counterclockwise" map to
# "clockwise". README "Data augmentation": the M texts swap left/right and clockwise/counterclockwise.
_MIRROR_WORDS = re.compile(
    r"\b(?:counter[- ]?clockwise|anti-?clockwise|clockwise|leftwards?|rightwards?|left|right)\b", re.IGNORECASE)


def _mirror_word(word: str) -> str:
    low = word.lower()
    if low.endswith("clockwise") and low != "clockwise":
        swapped = "clockwise"
    elif low == "clockwise":
        swapped = "counterclockwise"
    elif low.startswith("left"):
        swapped = "right" + low[4:]
    else:
        swapped = "left" + low[5:]
    if word.isupper():
        return swapped.upper()
    return swapped[0].upper() + swapped[1:] if word[0].isupper() else swapped


def mirror_caption(text: str) -> str:
    """Swap left <-> right (also leftward(s)/rightward(s)) and clockwise <-> counterclockwise
    (counter-clockwise, anticlockwise, ... -> clockwise), whole words only, keeping the case
    (``Left`` -> ``Right``, ``LEFT`` -> ``RIGHT``). Words like ``leftover`` are untouched; the
    verb "left" is swapped too, as in the released M texts' method."""
    return _MIRROR_WORDS.sub(lambda m: _mirror_word(m.group(0)), text)


def mirror_text_line(line: TextLine) -> TextLine:
    """``line`` for the mirrored motion: caption and token words swapped, times kept."""
    return replace(line, caption=mirror_caption(line.caption), tokens=[mirror_caption(t) for t in line.tokens])


# -- splits -----------------------------------------------------------------------------------------
SPLITS = ("train", "val", "test")
UNION_SPLITS = {"train_val": ("train", "val"), "all": ("train", "val", "test")}


def parse_split_file(data: bytes, name: str) -> list[str]:
    """Ids of a split file (``train.txt``, ...), one per line in file order, without extension:
    ``<digits>`` or ``M<digits>``. Lines are stripped and blank lines skipped; anything else that
    is not an id, and a repeated id, raise ``HumanML3DFormatError`` naming the line."""
    ids: list[str] = []
    seen: dict[str, int] = {}
    for number, raw in enumerate(_lines(_decode(data, name)), start=1):
        clip_id = raw.strip()
        if not clip_id:
            continue
        if not _CLIP_ID.fullmatch(clip_id):
            raise HumanML3DFormatError(f"{name}: line {number}: {clip_id!r} is not a HumanML3D id "
                                       f"(digits, optionally prefixed with M, no extension)")
        if clip_id in seen:
            raise HumanML3DFormatError(f"{name}: line {number}: id {clip_id} already listed on line {seen[clip_id]}")
        seen[clip_id] = number
        ids.append(clip_id)
    return ids


def split_table(files: dict[str, list[str]]) -> dict[str, str]:
    """``{id: split}`` (sorted by id) from the lists of ``train``/``val``/``test`` and, if given,
    ``train_val`` and ``all``, which must equal the union of their parts. An id in two of
    train/val/test, an id and its M copy in different splits, an unknown split name, or a union
    file whose parts are missing raise ``HumanML3DFormatError``."""
    unknown = sorted(set(files) - set(SPLITS) - set(UNION_SPLITS))
    if unknown:
        raise HumanML3DFormatError(f"split files: unknown split(s) {', '.join(unknown)} (known: "
                                   f"{', '.join(SPLITS + tuple(UNION_SPLITS))})")
    table: dict[str, str] = {}
    for split in SPLITS:
        for clip_id in files.get(split, []):
            if clip_id in table and table[clip_id] != split:
                raise HumanML3DFormatError(f"split files: {clip_id} is in both {table[clip_id]}.txt and {split}.txt")
            table[clip_id] = split
    for union, parts in UNION_SPLITS.items():
        if union not in files:
            continue
        missing = [p for p in parts if p not in files]
        if missing:
            raise HumanML3DFormatError(f"split files: {union}.txt given without "
                                       f"{', '.join(m + '.txt' for m in missing)}")
        want = {i for p in parts for i in files[p]}
        got = set(files[union])
        if got != want:
            extra, lacking = sorted(got - want), sorted(want - got)
            raise HumanML3DFormatError(
                f"split files: {union}.txt is not {' + '.join(parts)}: {len(extra)} extra id(s) "
                f"{extra[:5]}, {len(lacking)} missing {lacking[:5]}")
    for clip_id in sorted(table):
        if clip_id.startswith(MIRROR_PREFIX):
            original = clip_id[len(MIRROR_PREFIX):]
            if original in table and table[original] != table[clip_id]:
                raise HumanML3DFormatError(f"split files: {original} is in {table[original]}.txt but its mirror "
                                           f"{clip_id} in {table[clip_id]}.txt")
    return {clip_id: table[clip_id] for clip_id in sorted(table)}


__all__ = [
    "HumanML3DFormatError", "IndexRow", "TextLine", "parse_index_csv", "downsample_step", "pose_data_fps",
    "lead_in_frames", "amass_pose_data", "crop_index_row", "crop_frame_range", "mirror_permutation",
    "mirror_joints", "mirror_id", "parse_text_file", "format_text_line", "to_captions", "mirror_caption",
    "mirror_text_line", "parse_split_file", "split_table", "LEAD_IN_TRIM_SECONDS", "TARGET_FPS",
]
