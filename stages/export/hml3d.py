"""Write a HumanML3D-layout export and check it the way the T2M-GPT / MDM / text-to-motion loaders
read it.

Layout (shared/docs/humanml3d_t2mgpt.md §4.3-§4.4, §5.1; HumanML3D README)::

    new_joint_vecs/<id>.npy   (T, 263) float32 features
    new_joints/<id>.npy       (T, 22, 3) float32 joints recovered from the features, same T
    texts/<id>.txt            one ``caption#tokens#start#end`` line per caption
    Mean.npy, Std.npy         (263,) float32
    train.txt val.txt test.txt train_val.txt all.txt   one id per line

Loader facts the validator applies (Mael-zys/T2M-GPT ``dataset/dataset_tokenize.py``,
``dataset_TM_eval.py``, ``dataset_TM_train.py``; EricGuo5513/text-to-motion ``data/dataset.py``,
which MDM copies; doc §4.4, §5.2):

* ids: ``line.strip()`` of each split line; arrays ``np.load(new_joint_vecs/<id>.npy)``.
* length: a motion is skipped when ``len(motion) < 40 or len(motion) >= 200``, so 40 is kept and
  200 is not (``MIN_MOTION_LEN`` inclusive, ``MAX_MOTION_LEN`` exclusive). VQ training crops
  64-frame windows from the kept train motions.
* texts: ``line.strip().split('#')`` -> caption, tokens (``split(' ')``), ``float`` start and end,
  NaN -> 0.0; ``0.0#0.0`` is the whole clip; any other pair selects
  ``motion[int(start*20):int(end*20)]``, dropped when shorter than 40 or of 200+ frames. A clip
  without a surviving caption is dropped. The eval loader's word vectoriser splits every token on
  ``/``, so an empty token list fails there.
* The text-to-motion / T2M-GPT eval loaders wrap each clip in ``try: ... except: pass``: a missing
  or broken file silently removes the clip, which is why the validator reports it.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stages.export.tagger import tagger_name, tokenize_caption
from stages.readers.humanml3d import (MIRROR_PREFIX, SPLITS, UNION_SPLITS, HumanML3DFormatError, TextLine,
                                      format_text_line, parse_split_file, parse_text_file, split_table)
from stages.readers.paths import normalise_relative

FEATURE_DIM = 263
NUM_JOINTS = 22
FPS = 20  # HumanML3D motions and the loaders' int(seconds * 20)
MIN_MOTION_LEN = 40   # kept: len >= 40 (T2M-GPT dataset_tokenize.py / dataset_TM_eval.py, doc §5.2)
MAX_MOTION_LEN = 200  # kept: len < 200 (same lines: `len(motion) >= 200` is skipped)
VQ_WINDOW = 64        # T2M-GPT dataset_VQ.py window_size (doc §5.2)

FEATURES_DIR, JOINTS_DIR, TEXTS_DIR = "new_joint_vecs", "new_joints", "texts"
MEAN_FILE, STD_FILE = "Mean.npy", "Std.npy"
SPLIT_NAMES = SPLITS + tuple(UNION_SPLITS)  # train val test train_val all
EXPORT_ENTRIES = frozenset({FEATURES_DIR, JOINTS_DIR, TEXTS_DIR, MEAN_FILE, STD_FILE,
                            *(f"{name}.txt" for name in SPLIT_NAMES)})
_SUBDIR_EXT = {FEATURES_DIR: ".npy", JOINTS_DIR: ".npy", TEXTS_DIR: ".txt"}
_CLIP_ID = re.compile(r"M?[0-9]+")
_TOKEN = re.compile(r"[^\s/#]+/[^\s/#]+")
_PARTIAL_SUFFIX, _OLD_SUFFIX = ".hml3d-partial", ".hml3d-old"

# Problem kinds reported by validate_hml3d.
MISSING, UNREADABLE, SHAPE, DTYPE, NONFINITE, STATS = "missing", "unreadable", "shape", "dtype", "nonfinite", "stats"
TEXT, LENGTH, DROPPED, SPLIT, MIRROR, UNLISTED, LAYOUT = (
    "text", "length", "dropped-by-loader", "split", "mirror", "unlisted", "layout")


class HML3DExportError(ValueError):
    """``write_hml3d`` refused its input or its target folder; the message names the clip, field or path."""


@dataclass(frozen=True, order=True)
class Problem:
    """One defect of an export: ``path`` relative to the export root, ``what`` its kind, ``detail`` why."""

    path: str
    what: str
    detail: str


# -- writing ------------------------------------------------------------------------------------
_REQUIRED = object()


def _field(clip: Any, name: str, index: int, default: Any = _REQUIRED) -> Any:
    if isinstance(clip, Mapping):
        if name in clip:
            return clip[name]
    elif hasattr(clip, name):
        return getattr(clip, name)
    if default is _REQUIRED:
        raise HML3DExportError(f"clip #{index}: no {name!r} (key or attribute)")
    return default


def _shape_ok(shape: tuple[int, ...], want: tuple[int | None, ...]) -> bool:
    """``want`` with None for the frame axis (any length >= 1)."""
    return len(shape) == len(want) and all(w == n if w is not None else n >= 1 for n, w in zip(shape, want))


def _shape_text(want: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("T" if w is None else str(w) for w in want) + ("," if len(want) == 1 else "") + ")"


def _float32(value: Any, want: tuple[int | None, ...], what: str) -> np.ndarray:
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.floating):
        raise HML3DExportError(f"{what}: dtype {arr.dtype} is not a floating type")
    if not _shape_ok(arr.shape, want):
        raise HML3DExportError(f"{what}: shape {arr.shape}, expected {_shape_text(want)}")
    with np.errstate(over="ignore"):  # out-of-range float64 becomes inf, reported just below
        arr = np.ascontiguousarray(arr, dtype=np.float32)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise HML3DExportError(f"{what}: {int(bad.sum())} NaN or infinite value(s) (as float32), first at "
                               f"index {tuple(int(i) for i in np.argwhere(bad)[0])}")
    return arr


def _stats(mean: Any, std: Any) -> tuple[np.ndarray, np.ndarray]:
    mean32 = _float32(mean, (FEATURE_DIM,), "mean")
    std32 = _float32(std, (FEATURE_DIM,), "std")
    nonpositive = np.flatnonzero(std32 <= 0)
    if nonpositive.size:
        raise HML3DExportError(f"std: {nonpositive.size} dimension(s) <= 0, first {nonpositive[:5].tolist()}")
    return mean32, std32


def _check_splits(splits: Mapping[str, Iterable[str]]) -> dict[str, list[str]]:
    """``{split: sorted ids}`` for train/val/test; structural defects raise ``HML3DExportError``."""
    if not isinstance(splits, Mapping) or set(splits) != set(SPLITS):
        keys = sorted(splits) if isinstance(splits, Mapping) else type(splits).__name__
        raise HML3DExportError(f"splits: expected exactly the keys {', '.join(SPLITS)}, got {keys}")
    out: dict[str, list[str]] = {}
    owner: dict[str, str] = {}
    for split in SPLITS:
        if isinstance(splits[split], str):
            raise HML3DExportError(f"splits[{split!r}]: expected a list of ids, got a str")
        ids = list(splits[split])
        for clip_id in ids:
            if not isinstance(clip_id, str) or not _CLIP_ID.fullmatch(clip_id):
                raise HML3DExportError(f"splits[{split!r}]: {clip_id!r} is not a HumanML3D id (digits, optional M)")
            if clip_id in owner:
                raise HML3DExportError(f"splits: {clip_id} is listed in {owner[clip_id]} and again in {split}")
            owner[clip_id] = split
        out[split] = sorted(ids)
    for clip_id in sorted(owner):
        if clip_id.startswith(MIRROR_PREFIX):
            original = clip_id[len(MIRROR_PREFIX):]
            if owner.get(original) != owner[clip_id]:
                where = f"in {owner[original]}" if original in owner else "in no split"
                raise HML3DExportError(f"splits: mirror {clip_id} is in {owner[clip_id]} but {original} is {where}")
    return out


def _text_lines(clip_id: str, captions: Any, tokens: Any, backend: str) -> tuple[list[str], bool]:
    """The ``texts/<id>.txt`` lines of one clip and whether the tagger was used."""
    where = f"clip {clip_id}"
    if isinstance(captions, (str, bytes)) or not isinstance(captions, Iterable):
        raise HML3DExportError(f"{where}: captions must be a list of {{'text', 'start', 'end'}}")
    captions = list(captions)
    if not captions:
        raise HML3DExportError(f"{where}: no captions (every T2M-GPT / MDM text loader would drop the clip)")
    if tokens is not None:
        tokens = list(tokens)
        if len(tokens) != len(captions):
            raise HML3DExportError(f"{where}: {len(tokens)} token lists for {len(captions)} captions")
    lines, tagged = [], False
    for i, caption in enumerate(captions):
        at = f"{where}: caption {i}"
        if not isinstance(caption, Mapping) or not {"text", "start", "end"} <= set(caption):
            raise HML3DExportError(f"{at}: expected a mapping with 'text', 'start', 'end'")
        text = caption["text"]
        if not isinstance(text, str) or not text.strip():
            raise HML3DExportError(f"{at}: text must be a non-empty str")
        text = text.strip()
        if any(c in text for c in "#\r\n"):
            raise HML3DExportError(f"{at}: text {text!r} contains '#' or a line break, which the loaders split on")
        try:
            start, end = float(caption["start"]), float(caption["end"])
        except (TypeError, ValueError):
            raise HML3DExportError(f"{at}: start/end {caption['start']!r}/{caption['end']!r} are not numbers") from None
        if not (math.isfinite(start) and math.isfinite(end)) or start < 0 or end < start:
            raise HML3DExportError(f"{at}: start {start} / end {end} must be finite seconds with 0 <= start <= end "
                                   f"(0.0/0.0 = the whole clip)")
        words = None if tokens is None else tokens[i]
        if words is None:
            words, tagged = tokenize_caption(text, backend), True
        words = list(words)
        if not words:
            raise HML3DExportError(f"{at}: no word/POS token for {text!r} (the eval loader's vectoriser fails "
                                   f"on an empty token list)")
        for token in words:
            if not isinstance(token, str) or not _TOKEN.fullmatch(token):
                raise HML3DExportError(f"{at}: token {token!r} is not word/POS (no spaces, '#' or second '/')")
        lines.append(format_text_line(TextLine(caption=text, tokens=words, start=start, end=end)) + "\n")
    return lines, tagged


def _save_array(path: Path, arr: np.ndarray) -> int:
    """``np.save`` of a C-ordered float32 array, no pickle; the file's size."""
    with open(path, "wb") as fh:
        np.save(fh, arr, allow_pickle=False)
    return path.stat().st_size


def _save_text(path: Path, text: str) -> int:
    data = text.encode("utf-8")
    with open(path, "wb") as fh:
        fh.write(data)
    return len(data)


def _looks_like_export(path: Path) -> bool:
    """Exactly our layout: the ten top-level entries, subfolders holding only ``<id>.npy|txt`` files."""
    with os.scandir(path) as it:
        entries = {e.name: e for e in it}
    if set(entries) != EXPORT_ENTRIES:
        return False
    for name, entry in entries.items():
        is_dir = entry.is_dir(follow_symlinks=False)
        if is_dir != (name in _SUBDIR_EXT):
            return False
        if is_dir:
            with os.scandir(entry.path) as it:
                for sub in it:
                    stem, ext = os.path.splitext(sub.name)
                    if (not sub.is_file(follow_symlinks=False) or ext != _SUBDIR_EXT[name]
                            or not _CLIP_ID.fullmatch(stem)):
                        return False
    return True


def _target_state(out: Path) -> str:
    """'absent', 'empty', 'export' (a previous export) or 'other'."""
    if not out.exists() and not out.is_symlink():
        return "absent"
    if out.is_symlink() or not out.is_dir():
        return "other"
    if not any(out.iterdir()):
        return "empty"
    return "export" if _looks_like_export(out) else "other"


def _clear_leftover(path: Path) -> None:
    """Remove a ``.hml3d-partial`` / ``.hml3d-old`` folder left by an interrupted write: a real folder
    whose entries are export entries. Anything else under that name is refused."""
    if not path.exists() and not path.is_symlink():
        return
    if path.is_symlink() or not path.is_dir() or not set(os.listdir(path)) <= EXPORT_ENTRIES:
        raise HML3DExportError(f"{path}: exists and is not a leftover of an interrupted export; remove it by hand")
    shutil.rmtree(path)


def write_hml3d(out_dir: str | os.PathLike, clips: Iterable[Any], mean: Any, std: Any,
                splits: Mapping[str, Iterable[str]], *, overwrite: bool = False,
                tagger: str = "auto") -> dict[str, Any]:
    """Write a HumanML3D-layout export to ``out_dir`` and return a summary.

    ``clips``: dicts or objects with ``id`` (``000000``/``M000000``), ``features`` (T, 263),
    ``joints`` (T, 22, 3) (floating arrays, written as float32), ``captions``
    ([{"text", "start", "end"}], seconds, 0.0/0.0 = whole clip) and ``tokens`` (None, or one
    ``word/POS`` list or None per caption; None is filled by ``tokenize_caption(text, tagger)``).
    ``splits``: ``{"train", "val", "test"}`` -> ids, each id a clip, in at most one split, a mirror
    in its original's split. Split files are written sorted, ``train_val`` = train + val, ``all`` =
    all three. A clip in no split is written but listed nowhere (as the release's 007975 /
    M007975); ``validate_hml3d`` reports its files as "unlisted".

    The export is built in ``<out_dir>.hml3d-partial`` beside it and renamed into place, so a
    failure leaves no partial export. ``out_dir`` may be absent or empty; a previous export (exactly
    this layout) is replaced only with ``overwrite=True``; anything else is refused. Bad input
    raises ``HML3DExportError`` before anything is published. Not safe against two concurrent
    writers of the same ``out_dir``.

    Summary: ``clips``, ``mirrors``, ``unlisted`` (clips in no split), ``captions``, ``frames`` (feature rows), ``splits`` (ids per
    split file), ``files``, ``bytes`` and ``tagger`` (``tagger_name()`` if any caption was tagged).
    """
    out = Path(out_dir)
    state = _target_state(out)
    if state == "other":
        raise HML3DExportError(f"{out}: exists and is not empty nor a previous HumanML3D export; refusing to write")
    if state == "export" and not overwrite:
        raise HML3DExportError(f"{out}: holds a previous export; pass overwrite=True to replace it")
    mean32, std32 = _stats(mean, std)
    split_ids = _check_splits(splits)
    owner = {clip_id: split for split, ids in split_ids.items() for clip_id in ids}

    partial = out.parent / f"{out.name}{_PARTIAL_SUFFIX}"
    _clear_leftover(partial)
    summary = {"clips": 0, "mirrors": 0, "unlisted": 0, "captions": 0, "frames": 0, "files": 0, "bytes": 0, "tagger": None}
    try:
        for sub in _SUBDIR_EXT:
            (partial / sub).mkdir(parents=True)
        seen: set[str] = set()
        tagged = False
        for index, clip in enumerate(clips):
            clip_id = _field(clip, "id", index)
            if not isinstance(clip_id, str) or not _CLIP_ID.fullmatch(clip_id):
                raise HML3DExportError(f"clip #{index}: id {clip_id!r} is not a HumanML3D id (digits, optional M)")
            if clip_id in seen:
                raise HML3DExportError(f"clip #{index}: id {clip_id} given twice")
            seen.add(clip_id)
            features = _float32(_field(clip, "features", index), (None, FEATURE_DIM), f"clip {clip_id}: features")
            joints = _float32(_field(clip, "joints", index), (None, NUM_JOINTS, 3), f"clip {clip_id}: joints")
            if joints.shape[0] != features.shape[0]:
                raise HML3DExportError(f"clip {clip_id}: joints have {joints.shape[0]} frames, features "
                                       f"{features.shape[0]}")
            lines, used_tagger = _text_lines(clip_id, _field(clip, "captions", index),
                                             _field(clip, "tokens", index, None), tagger)
            tagged |= used_tagger
            summary["bytes"] += _save_array(partial / FEATURES_DIR / f"{clip_id}.npy", features)
            summary["bytes"] += _save_array(partial / JOINTS_DIR / f"{clip_id}.npy", joints)
            summary["bytes"] += _save_text(partial / TEXTS_DIR / f"{clip_id}.txt", "".join(lines))
            summary["clips"] += 1
            summary["mirrors"] += clip_id.startswith(MIRROR_PREFIX)
            summary["unlisted"] += clip_id not in owner
            summary["captions"] += len(lines)
            summary["frames"] += int(features.shape[0])
        missing = sorted(set(owner) - seen)
        if missing:
            raise HML3DExportError(f"splits: {len(missing)} id(s) without a clip, first {missing[:5]}")
        summary["bytes"] += _save_array(partial / MEAN_FILE, mean32)
        summary["bytes"] += _save_array(partial / STD_FILE, std32)
        lists = dict(split_ids)
        for union, parts in UNION_SPLITS.items():
            lists[union] = sorted(i for p in parts for i in split_ids[p])
        for name in SPLIT_NAMES:
            summary["bytes"] += _save_text(partial / f"{name}.txt", "".join(f"{i}\n" for i in lists[name]))
        summary["splits"] = {name: len(lists[name]) for name in SPLIT_NAMES}
        summary["files"] = 3 * summary["clips"] + 2 + len(SPLIT_NAMES)
        summary["tagger"] = tagger_name(tagger) if tagged else None
        _publish(partial, out, overwrite)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return summary


def _publish(partial: Path, out: Path, overwrite: bool) -> None:
    """Move the finished export into place (two renames when a previous export is replaced); the
    target is checked again, as it may have changed while the export was written."""
    state = _target_state(out)
    if state == "other" or (state == "export" and not overwrite):
        raise HML3DExportError(f"{out}: changed while the export was written; nothing published")
    if state == "empty":
        out.rmdir()
    if state != "export":
        os.replace(partial, out)
        return
    old = out.parent / f"{out.name}{_OLD_SUFFIX}"
    _clear_leftover(old)
    os.replace(out, old)
    try:
        os.replace(partial, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old)


# -- validation ---------------------------------------------------------------------------------
def _rel(*parts: str) -> str:
    return normalise_relative("/".join(parts), "hml3d export")


def _read_lines(root: Path, rel: str, problems: list[Problem]) -> list[str] | None:
    """Decoded lines as ``readlines`` + universal newlines give them, without the empty piece after
    a final newline; None (and a problem) when the file is absent or not UTF-8."""
    path = root / rel
    if not path.is_file():
        problems.append(Problem(rel, MISSING, "file is absent"))
        return None
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        problems.append(Problem(rel, UNREADABLE, f"not UTF-8 (byte offset {exc.start})"))
        return None
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    return lines[:-1] if lines and lines[-1] == "" else lines


def _reader_message(exc: Exception, rel: str) -> str:
    message = str(exc)
    return message[len(rel) + 2:] if message.startswith(f"{rel}: ") else message


def _check_split_files(root: Path, problems: list[Problem]) -> dict[str, list[str]]:
    """Valid ids per split file (files that are absent are left out)."""
    lists: dict[str, list[str]] = {}
    for name in SPLIT_NAMES:
        rel = f"{name}.txt"
        lines = _read_lines(root, rel, problems)
        if lines is None:
            continue
        ids: list[str] = []
        first_line: dict[str, int] = {}
        for number, raw in enumerate(lines, start=1):
            if not raw.strip():
                problems.append(Problem(rel, SPLIT, f"line {number}: blank line (the loaders read it as id '')"))
                continue
            try:  # the reader's id rule, with the real line number
                parsed = parse_split_file(("\n" * (number - 1) + raw).encode("utf-8"), rel)
            except HumanML3DFormatError as exc:
                problems.append(Problem(rel, SPLIT, _reader_message(exc, rel)))
                continue
            if not parsed:  # only a byte-order mark
                problems.append(Problem(rel, SPLIT, f"line {number}: blank line (the loaders read it as id '')"))
                continue
            clip_id = parsed[0]
            if clip_id in first_line:
                problems.append(Problem(rel, SPLIT, f"line {number}: id {clip_id} repeats line {first_line[clip_id]}"))
                continue
            first_line[clip_id] = number
            ids.append(clip_id)
        disorder = [i for i in range(1, len(ids)) if ids[i] < ids[i - 1]]
        if disorder:
            i = disorder[0]
            problems.append(Problem(rel, SPLIT, f"not sorted: {len(disorder)} id(s) out of order, first "
                                                f"{ids[i]} after {ids[i - 1]} (line {first_line[ids[i]]})"))
        lists[name] = ids
    owner: dict[str, str] = {}
    for split in SPLITS:
        for clip_id in lists.get(split, []):
            if clip_id in owner:
                problems.append(Problem(f"{split}.txt", SPLIT, f"id {clip_id} is also in {owner[clip_id]}.txt"))
            else:
                owner[clip_id] = split
    for union, parts in UNION_SPLITS.items():
        if union not in lists or any(p not in lists for p in parts):
            continue
        want = {i for p in parts for i in lists[p]}
        got = set(lists[union])
        for clip_id in sorted(got - want):
            problems.append(Problem(f"{union}.txt", SPLIT, f"id {clip_id} is not in {' + '.join(parts)}"))
        for clip_id in sorted(want - got):
            problems.append(Problem(f"{union}.txt", SPLIT, f"id {clip_id} of {' + '.join(parts)} is missing"))
    for clip_id in sorted(owner):
        if clip_id.startswith(MIRROR_PREFIX):
            original = clip_id[len(MIRROR_PREFIX):]
            if original not in owner:
                problems.append(Problem(f"{owner[clip_id]}.txt", SPLIT,
                                        f"mirror {clip_id}: its original {original} is in no split"))
            elif owner[original] != owner[clip_id]:
                problems.append(Problem(f"{owner[clip_id]}.txt", SPLIT, f"mirror {clip_id} is in "
                                        f"{owner[clip_id]}.txt but its original {original} in {owner[original]}.txt"))
    return lists


def _load(root: Path, rel: str, problems: list[Problem]) -> np.ndarray | None:
    path = root / rel
    if not path.is_file():
        problems.append(Problem(rel, MISSING, "file is absent"))
        return None
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        problems.append(Problem(rel, UNREADABLE, f"np.load failed: {exc}"))
        return None
    if not isinstance(arr, np.ndarray):
        problems.append(Problem(rel, UNREADABLE, "not a single .npy array"))
        return None
    return arr


def _check_array(arr: np.ndarray, rel: str, want: tuple[int | None, ...], problems: list[Problem]) -> bool:
    """Shape ``want`` (None: frames, >= 1), float32, finite; True when the shape is right."""
    shape_ok = _shape_ok(arr.shape, want)
    if not shape_ok:
        problems.append(Problem(rel, SHAPE, f"shape {arr.shape}, expected {_shape_text(want)}"))
    if arr.dtype != np.float32:
        problems.append(Problem(rel, DTYPE, f"dtype {arr.dtype}, expected float32"))
    if np.issubdtype(arr.dtype, np.number):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        if bad:
            problems.append(Problem(rel, NONFINITE, f"{bad} NaN or infinite value(s)"))
    return shape_ok


def _window(frames: int, start: float, end: float) -> int:
    """Frames of ``motion[int(start*20):int(end*20)]`` for a motion of ``frames`` rows."""
    return len(range(frames)[int(start * FPS):int(end * FPS)])


def _check_texts(root: Path, clip_id: str, frames: int | None, problems: list[Problem]) -> None:
    rel = _rel(TEXTS_DIR, f"{clip_id}.txt")
    lines = _read_lines(root, rel, problems)
    if lines is None:
        return
    usable = 0
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            problems.append(Problem(rel, TEXT, f"line {number}: blank line (the eval loader fails on it and "
                                               f"drops the clip)"))
            continue
        if raw.count("#") != 3:
            problems.append(Problem(rel, TEXT, f"line {number}: {raw.count('#')} '#' separators, expected 3 "
                                               f"(the loaders split on every '#')"))
            continue
        try:  # the reader's line rules, with the real line number
            parsed = parse_text_file(("\n" * (number - 1) + raw).encode("utf-8"), rel)
        except HumanML3DFormatError as exc:
            problems.append(Problem(rel, TEXT, _reader_message(exc, rel)))
            continue
        line = parsed[0]
        if not line.tokens:
            problems.append(Problem(rel, TEXT, f"line {number}: no tokens (the eval loader's word vectoriser "
                                               f"fails on an empty token)"))
            continue
        if line.start == 0.0 and line.end == 0.0:
            usable += 1
        elif frames is not None:
            n = _window(frames, line.start, line.end)
            if n < MIN_MOTION_LEN or n >= MAX_MOTION_LEN:
                problems.append(Problem(rel, DROPPED, f"line {number}: window {line.start}-{line.end} s = frames "
                                        f"[{int(line.start * FPS)}:{int(line.end * FPS)}] of {frames} -> {n} frames, "
                                        f"outside [{MIN_MOTION_LEN}, {MAX_MOTION_LEN}): the loaders drop it"))
            else:
                usable += 1
    if not lines:
        problems.append(Problem(rel, TEXT, "no caption lines"))
    elif usable == 0 and frames is not None:
        problems.append(Problem(rel, DROPPED, "no caption survives the loaders' rules: the clip is dropped"))


def _check_clip(root: Path, clip_id: str, problems: list[Problem]) -> int | None:
    """Checks one listed id; its frame count when its features are usable."""
    frames = None
    vec_rel = _rel(FEATURES_DIR, f"{clip_id}.npy")
    vecs = _load(root, vec_rel, problems)
    if vecs is not None and _check_array(vecs, vec_rel, (None, FEATURE_DIM), problems):
        frames = int(vecs.shape[0])
        if frames < MIN_MOTION_LEN or frames >= MAX_MOTION_LEN:
            problems.append(Problem(vec_rel, LENGTH, f"{frames} frames, outside [{MIN_MOTION_LEN}, "
                                    f"{MAX_MOTION_LEN}): T2M-GPT tokenisation, GPT training and evaluation "
                                    f"skip it"))
    joint_rel = _rel(JOINTS_DIR, f"{clip_id}.npy")
    joints = _load(root, joint_rel, problems)
    if joints is not None and _check_array(joints, joint_rel, (None, NUM_JOINTS, 3), problems):
        if frames is not None and joints.shape[0] != frames:
            problems.append(Problem(joint_rel, SHAPE, f"{joints.shape[0]} frames, but {vec_rel} has {frames}"))
    _check_texts(root, clip_id, frames, problems)
    return frames


def _check_stats(root: Path, problems: list[Problem]) -> None:
    for name in (MEAN_FILE, STD_FILE):
        arr = _load(root, name, problems)
        if arr is None or not _check_array(arr, name, (FEATURE_DIM,), problems):
            continue
        if name == STD_FILE and np.issubdtype(arr.dtype, np.number):
            nonpositive = np.flatnonzero(~(arr > 0) & np.isfinite(arr))
            if nonpositive.size:
                problems.append(Problem(name, STATS, f"{nonpositive.size} dimension(s) <= 0, first "
                                                     f"{nonpositive[:5].tolist()}"))


def _check_layout(root: Path, listed: set[str], problems: list[Problem]) -> None:
    for entry in sorted(os.listdir(root)):
        if entry not in EXPORT_ENTRIES:
            problems.append(Problem(entry, LAYOUT, "not part of the HumanML3D layout"))
    for sub, ext in _SUBDIR_EXT.items():
        folder = root / sub
        if not folder.is_dir():
            problems.append(Problem(sub, MISSING, "folder is absent"))
            continue
        for name in sorted(os.listdir(folder)):
            stem, got_ext = os.path.splitext(name)
            if got_ext != ext or not _CLIP_ID.fullmatch(stem):
                problems.append(Problem(f"{sub}/{name}", LAYOUT, f"not <id>{ext}"))
            elif stem not in listed:
                problems.append(Problem(f"{sub}/{name}", UNLISTED, "id is in no split file"))


def validate_hml3d(root: str | os.PathLike) -> list[Problem]:
    """Every problem of the export at ``root`` that the T2M-GPT / MDM loaders would trip on or
    silently drop (see the module docstring), sorted by path, kind and detail. Empty = clean."""
    root = Path(root)
    if not root.is_dir():
        return [Problem(".", MISSING, f"{root} is not a folder")]
    problems: list[Problem] = []
    lists = _check_split_files(root, problems)
    listed = {clip_id for ids in lists.values() for clip_id in ids}
    frames = {clip_id: _check_clip(root, clip_id, problems) for clip_id in sorted(listed)}
    for clip_id in sorted(listed):
        original = clip_id[len(MIRROR_PREFIX):] if clip_id.startswith(MIRROR_PREFIX) else None
        if original in frames and None not in (frames[clip_id], frames[original]) \
                and frames[clip_id] != frames[original]:
            problems.append(Problem(_rel(FEATURES_DIR, f"{clip_id}.npy"), MIRROR,
                                    f"{frames[clip_id]} frames, its original {original} has {frames[original]}"))
    _check_stats(root, problems)
    _check_layout(root, listed, problems)
    if len(lists) == len(SPLIT_NAMES) and not any(p.what == SPLIT for p in problems):
        try:  # the reader's own split rules, as a cross-check
            split_table({name: lists[name] for name in SPLIT_NAMES})
        except HumanML3DFormatError as exc:
            problems.append(Problem("all.txt", SPLIT, str(exc)))
    return sorted(set(problems))


def format_problems(problems: Iterable[Problem]) -> str:
    """A report: a count per kind, then one ``path: kind: detail`` line per problem."""
    problems = sorted(problems)
    if not problems:
        return "no problems"
    kinds: dict[str, int] = {}
    for p in problems:
        kinds[p.what] = kinds.get(p.what, 0) + 1
    head = f"{len(problems)} problem(s): " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items()))
    return "\n".join([head] + [f"{p.path}: {p.what}: {p.detail}" for p in problems])


__all__ = ["write_hml3d", "validate_hml3d", "format_problems", "Problem", "HML3DExportError", "FEATURE_DIM",
           "NUM_JOINTS", "MIN_MOTION_LEN", "MAX_MOTION_LEN", "EXPORT_ENTRIES"]
