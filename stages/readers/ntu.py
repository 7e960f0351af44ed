"""NTU RGB+D 60 / 120 reader: Kinect v2 ``.skeleton`` files (docs: shared/docs/sources.md §1, §6.4).

File grammar (sources.md §1.2): whitespace-separated numbers, LF or CRLF. The frame count F; per
frame the body count B (0 allowed); per body a 10-token header ``bodyID clippedEdges
handLeftConfidence handLeftState handRightConfidence handRightState isRestricted leanX leanY
trackingState``, the joint count (always 25) and 25 joint lines of 12 tokens ``x y z depthX depthY
colorX colorY orientW orientX orientY orientZ jointTrackingState``.

Parsing (``parse_skeleton_bytes``) treats the whole file as one stream of numbers, as the official
MATLAB reader does, and ignores line boundaries:

1. every token of the file is converted to float64 at once: with pyarrow when it is importable
   (``ascii_split_whitespace`` and one ``cast`` per ~1 MiB slice; ~160 MB/s on one core, see
   bench/bench_ntu_parse.py), else with numpy (one ``np.fromstring`` with a whitespace separator;
   ~50 MB/s). Both give the correctly rounded doubles, the same as Python's ``float``;
2. the structure is walked on those numbers, one step per frame (bodies are 311 tokens; the joint
   counts are checked afterwards, vectorised), no per-token work;
3. every body's joint block is gathered in one vectorised copy; bodyIDs (64-bit tracking ids, above
   2**53) and the counts are re-read from their token text as exact int64.

Every problem is an ``NtuFormatError`` (a ``ValueError``) whose message names the file, the byte
offset and line, and the reason: truncated file, wrong joint count, non-numeric token, a count or
bodyID that is not an integer, an integer field (hand states, tracking states, ...) that is not an
integer value, a joint tracking state outside 0-2, or data after the last frame.

Actors (``track_actors``, used by ``read_ntu``) are tracked by bodyID, not by listing order (the
official Python reader fills slots in per-frame listing order, so a slot can change person;
oracle README caveat 1):

* a body record is *valid* when its 25 x, y, z are finite and no joint is exactly (0, 0, 0) (NaN
  rows and all-zero rows, issue #9 in sources.md §1.4, make the frame invalid for that actor);
* noise bodies (chairs, tables: "Y spread small compared with X spread", shahroudy/NTURGB-D README
  FAQ and issue #31, as summarised in sources.md §1.3) are dropped: a track is noise when, in more
  than ``NOISE_FRAME_FRACTION`` (0.5) of its valid frames, the X spread of its joints exceeds
  ``NOISE_SPREAD_RATIO`` (0.8) times their Y spread, i.e. Y spread < 1.25 x X spread. The numbers
  are this reader's choice (the sources give the rule, not a threshold). A noise track is only
  dropped when a track that is not noise remains;
* tracks are ranked by motion: the sum over joints and x, y, z of the variance over the track's
  valid frames (the maintainer's "largest motion variance" advice, sources.md §1.3). The first
  fills actor 0 (the main actor). Each next track joins the first actor whose frames it does not
  overlap (so a person whose bodyID changed after a tracking loss stays one actor), else opens a
  new actor while there are fewer than ``max_actors`` (2); otherwise it is dropped and noted.

``read_ntu`` returns a ``schemas.clip.ClipRecord``: joints (P, T, 25, 3) float32 metres in frame
``kinect_camera`` (T = F, every frame of the file, empty ones included); channels ``depth_xy``,
``color_xy``, ``orientation`` (w, x, y, z) as float32 and ``tracking_state`` (P, T, 25, 1) int8.
Frames where an actor is absent hold NaN (tracking state 0) and are invalid in ``valid``.
P is the number of actors found (0, 1 or 2); nothing is padded.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np

from schemas.clip import ClipRecord
from stages.readers.ntu_naming import (  # noqa: F401  (re-exported: the reader's public API)
    CLASS_NAMES, NTU120_XSUB_TRAIN_SUBJECTS, NTU60_ACTIONS, NTU60_SETUPS, NTU60_XSUB_TRAIN_SUBJECTS,
    NTU60_XVIEW_TRAIN_CAMERAS, NtuFormatError, NtuName, NtuNameError, SPLITS, TWO_PERSON_ACTIONS, class_name,
    filter_missing, is_two_person, list_samples, load_missing_list, ntu120_xset_split, ntu120_xsub_split,
    ntu60_xsub_split, ntu60_xview_split, ntu_split, parse_ntu_name,
)

try:  # optional: ~2-3x faster number conversion; numpy is the fallback
    import pyarrow as _pa
    import pyarrow.compute as _pc
except ImportError:  # pragma: no cover - depends on the environment
    _pa = _pc = None

__all__ = [
    "NtuFormatError", "NtuNameError", "NtuName", "NtuFile", "Tracking", "parse_ntu_name", "parse_skeleton_bytes",
    "parse_skeleton_file", "track_actors", "read_ntu", "read_ntu_bytes", "load_missing_list", "list_samples",
    "filter_missing", "ntu60_xsub_split", "ntu60_xview_split", "ntu120_xsub_split", "ntu120_xset_split",
    "ntu_split", "SPLITS", "is_two_person", "class_name", "CLASS_NAMES", "TWO_PERSON_ACTIONS", "BACKENDS",
]

SOURCE = "ntu_rgbd"
SKELETON = "ntu25"  # schemas/skeletons.py NTU_25 (sources.md §6.4)
FRAME = "kinect_camera"
FPS = 30.0  # [S] sources.md §1.2
LABEL_SPACE = "ntu120"
NUM_JOINTS = 25
HEADER_TOKENS = 10
JOINT_TOKENS = 12
BODY_TOKENS = HEADER_TOKENS + 1 + NUM_JOINTS * JOINT_TOKENS  # 311: header, joint count, joints
HEADER_FIELDS = ("bodyID", "clippedEdges", "handLeftConfidence", "handLeftState", "handRightConfidence",
                 "handRightState", "isRestricted", "leanX", "leanY", "trackingState")
JOINT_FIELDS = ("x", "y", "z", "depthX", "depthY", "colorX", "colorY", "orientW", "orientX", "orientY",
                "orientZ", "jointTrackingState")
_HEADER_INT_COLS = (1, 2, 3, 4, 5, 6, 9)  # integer header fields besides bodyID

NOISE_SPREAD_RATIO = 0.8  # a frame is "flat" when X spread > 0.8 * Y spread
NOISE_FRAME_FRACTION = 0.5  # a track is noise when more than half of its valid frames are flat
MAX_ACTORS = 2

_WS = b"\t\n\x0b\x0c\r "  # ASCII whitespace, the same set for pyarrow, numpy and bytes.split
_NONWS_RE = re.compile(rb"[^\t\n\x0b\x0c\r ]")
_TOKEN_END_RE = re.compile(rb"[^\t\n\x0b\x0c\r ][\t\n\x0b\x0c\r ]")
_INT_RE = re.compile(rb"-?[0-9]+")
_CHUNK = 1 << 20  # bytes per pyarrow conversion slice
_INT64_MIN, _INT64_MAX = -(1 << 63), (1 << 63) - 1
_INT32_LIMIT = float(1 << 31)
_INT64_LIMIT = float(1 << 62)


class _TokenError(Exception):
    """Internal: token ``index`` is bad; turned into an ``NtuFormatError`` with its byte offset.
    With ``show``, the token's text is appended to ``reason``."""

    def __init__(self, index: int, reason: str, show: bool = False):
        super().__init__(reason)
        self.index = index
        self.reason = reason
        self.show = show


class _Truncated(Exception):
    """Internal: the file ends before the structure does."""


# -- tokens --------------------------------------------------------------------------------------
def _token_bounds(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Byte offsets where each token starts and ends (exclusive), vectorised."""
    buf = np.frombuffer(data, dtype=np.uint8)
    in_token = (buf != 32) & ((buf - np.uint8(9)) > 4)  # not space, not \t \n \v \f \r (9-13)
    edges = np.flatnonzero(np.diff(in_token.view(np.int8), prepend=np.int8(0), append=np.int8(0)))
    return edges[0::2], edges[1::2]


def _first_failure(lo: int, hi: int, ok) -> int:
    """Smallest i in [lo, hi) such that ``ok(lo, i + 1)`` fails, given that ``ok(lo, hi)`` fails
    and ``ok`` is monotone; bisection costs about two conversions of the range."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(lo, mid):
            lo = mid
        else:
            hi = mid
    return lo


class _Tokens:
    """All tokens of one file converted to float64 (``values``), plus exact int64 re-reads."""

    values: np.ndarray

    def __init__(self, data: bytes):
        self.data = data
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self._bounds is None:
            self._bounds = _token_bounds(self.data)
        return self._bounds

    def text(self, i: int) -> bytes:
        starts, ends = self.bounds()
        return self.data[starts[i]:ends[i]]

    def offset(self, i: int) -> int:
        starts, _ = self.bounds()
        return int(starts[i]) if i < len(starts) else len(self.data)

    def ints(self, idx: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _ArrowTokens(_Tokens):
    def __init__(self, data: bytes):
        super().__init__(data)
        buf = _pa.py_buffer(data)
        # Every token but the last takes at least 2 bytes (itself and a separator), so this bounds
        # the count. np.empty only reserves the pages; each slice's values are copied in while
        # they are still in cache (one np.concatenate at the end would reread them all).
        out = np.empty(len(data) // 2 + 1, np.float64)
        self._chunks, bases, base = [], [], 0
        for start, end in _spans(data):
            text = _pa.LargeStringArray.from_buffers(1, _pa.py_buffer(np.array([start, end], np.int64)), buf)
            toks = _pc.list_flatten(_pc.ascii_split_whitespace(text))
            try:
                vals = _pc.cast(toks, _pa.float64())
            except _pa.ArrowInvalid:
                bad = _first_failure(0, len(toks), lambda a, b: _arrow_ok(toks.slice(a, b - a), _pa.float64()))
                raise _TokenError(base + bad, "non-numeric token", show=True) from None
            out[base:base + len(toks)] = vals.to_numpy(zero_copy_only=False)
            self._chunks.append(toks)
            bases.append(base)
            base += len(toks)
        self.values = out[:base]
        self._bases = np.asarray(bases, dtype=np.int64)

    def ints(self, idx: np.ndarray) -> np.ndarray:
        out = np.empty(len(idx), np.int64)
        if len(idx) == 0:
            return out
        order = np.argsort(idx, kind="stable")
        sorted_idx = idx[order]
        chunk_of = np.searchsorted(self._bases, sorted_idx, side="right") - 1
        cuts = np.flatnonzero(np.diff(chunk_of)) + 1
        for part in np.split(np.arange(len(sorted_idx)), cuts):
            c = int(chunk_of[part[0]])
            local = sorted_idx[part] - self._bases[c]
            sel = self._chunks[c].take(_pa.array(local, _pa.int64()))
            try:
                out[order[part]] = _pc.cast(sel, _pa.int64()).to_numpy(zero_copy_only=False)
            except _pa.ArrowInvalid:
                bad = _first_failure(0, len(sel), lambda a, b: _arrow_ok(sel.slice(a, b - a), _pa.int64()))
                raise _TokenError(int(sorted_idx[part[bad]]), "expected an integer, got", show=True) from None
        return out


def _arrow_ok(arr, typ) -> bool:
    try:
        _pc.cast(arr, typ)
        return True
    except _pa.ArrowInvalid:
        return False


def _spans(data: bytes) -> list[tuple[int, int]]:
    """Cut ``data`` into slices of about ``_CHUNK`` bytes that start and end on a token."""
    n = len(data)
    end_all = n
    while end_all > 0 and data[end_all - 1] in _WS:
        end_all -= 1
    m = _NONWS_RE.search(data, 0, end_all)
    pos = m.start() if m else end_all
    spans = []
    while pos < end_all:
        m = _TOKEN_END_RE.search(data, pos + _CHUNK, end_all) if pos + _CHUNK < end_all else None
        end = m.start() + 1 if m else end_all
        spans.append((pos, end))
        m = _NONWS_RE.search(data, end, end_all)
        pos = m.start() if m else end_all
    return spans


class _NumpyTokens(_Tokens):
    def __init__(self, data: bytes):
        super().__init__(data)
        starts, ends = self.bounds()
        n = len(starts)
        if n == 0:
            self.values = np.empty(0, np.float64)
            return
        values = self._convert(int(starts[0]), int(ends[-1]), n)
        if values is None:
            bad = _first_failure(0, n, lambda a, b: self._convert(int(starts[a]), int(ends[b - 1]), b - a) is not None)
            raise _TokenError(bad, "non-numeric token", show=True)
        self.values = values

    def _convert(self, start: int, end: int, count: int) -> np.ndarray | None:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                values = np.fromstring(self.data[start:end], dtype=np.float64, sep=" ")
            except (ValueError, DeprecationWarning):
                return None
        # Each token either converts whole to one number or stops the conversion, so the count
        # matches exactly when every token is a number.
        return values if len(values) == count else None

    def ints(self, idx: np.ndarray) -> np.ndarray:
        out = np.empty(len(idx), np.int64)
        for k, i in enumerate(idx.tolist()):
            tok = self.text(i)
            value = int(tok) if _INT_RE.fullmatch(tok) else None
            if value is None or not _INT64_MIN <= value <= _INT64_MAX:
                raise _TokenError(i, "expected an integer, got", show=True)
            out[k] = value
        return out


BACKENDS = ("arrow", "numpy") if _pa is not None else ("numpy",)


def _show(tok: bytes) -> str:
    return repr(tok[:40] + (b"..." if len(tok) > 40 else b""))


# -- parsed file ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class NtuFile:
    """One parsed ``.skeleton`` file: every body record in file order (N records).

    ``frame[i]`` is the frame of record i and ``slot[i]`` its position in that frame's listing
    (the official reader's slot). ``joints`` holds the 12 joint fields as float64, exactly the
    file's decimals (correctly rounded); ``xyz`` etc. are views of it."""

    name: str
    n_frames: int
    body_counts: np.ndarray  # (F,) int32 bodies listed in each frame
    frame: np.ndarray  # (N,) int32
    slot: np.ndarray  # (N,) int32
    body_id: np.ndarray  # (N,) int64, exact
    clipped_edges: np.ndarray  # (N,) int32
    hand_left_confidence: np.ndarray  # (N,) int32
    hand_left_state: np.ndarray  # (N,) int32
    hand_right_confidence: np.ndarray  # (N,) int32
    hand_right_state: np.ndarray  # (N,) int32
    is_restricted: np.ndarray  # (N,) int32
    lean: np.ndarray  # (N, 2) float64 leanX, leanY
    tracking_state: np.ndarray  # (N,) int32
    joints: np.ndarray  # (N, 25, 12) float64, JOINT_FIELDS order

    @property
    def n_records(self) -> int:
        return int(self.body_id.shape[0])

    @property
    def xyz(self) -> np.ndarray:
        """(N, 25, 3) camera-space metres."""
        return self.joints[:, :, 0:3]

    @property
    def depth_xy(self) -> np.ndarray:
        """(N, 25, 2) depth-image pixels."""
        return self.joints[:, :, 3:5]

    @property
    def color_xy(self) -> np.ndarray:
        """(N, 25, 2) colour-image pixels."""
        return self.joints[:, :, 5:7]

    @property
    def orientation(self) -> np.ndarray:
        """(N, 25, 4) quaternion, w x y z."""
        return self.joints[:, :, 7:11]

    @property
    def joint_tracking_state(self) -> np.ndarray:
        """(N, 25) int8: 2 tracked, 1 inferred, 0 not tracked."""
        return self.joints[:, :, 11].astype(np.int8)


def parse_skeleton_bytes(data: bytes, name: str, *, backend: str | None = None) -> NtuFile:
    """Parse the bytes of a ``.skeleton`` file (see the module docstring).

    ``name`` is used in error messages (a path or sample name). ``backend`` is ``"arrow"`` or
    ``"numpy"`` (default: arrow when pyarrow is importable); both give identical results and
    errors. Raises ``NtuFormatError`` and nothing else for malformed content."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"{name}: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    backend = backend or BACKENDS[0]
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
    tokens: _Tokens | None = None
    try:
        tokens = (_ArrowTokens if backend == "arrow" else _NumpyTokens)(data)
        return _build(tokens, name)
    except _TokenError as e:
        where = tokens or _Tokens(data)
        reason = f"{e.reason} {_show(where.text(e.index))}" if e.show else e.reason
        raise NtuFormatError(f"{name}: {_where(data, where.offset(e.index))}: {reason}") from None
    except _Truncated as e:
        raise NtuFormatError(f"{name}: {_where(data, len(data))}: truncated file: {e}") from None


def parse_skeleton_file(path: str | os.PathLike, *, backend: str | None = None) -> NtuFile:
    """``parse_skeleton_bytes`` of a file's bytes; the error messages name ``path``."""
    path = os.fspath(path)
    with open(path, "rb") as f:
        return parse_skeleton_bytes(f.read(), path, backend=backend)


def _where(data: bytes, offset: int) -> str:
    line = data.count(b"\n", 0, offset) + 1
    return f"byte {offset} (line {line}{', end of file' if offset >= len(data) else ''})"


def _build(tokens: _Tokens, name: str) -> NtuFile:
    values = tokens.values
    n = len(values)
    if n == 0:
        raise _Truncated("no frame count (empty file)")
    vals = memoryview(values)  # Python floats per index, faster than numpy scalars
    frames = vals[0]
    if not (0 <= frames < _INT64_LIMIT and frames == int(frames)):  # NaN and inf fail the range test
        raise _TokenError(0, "the frame count must be a non-negative integer, got", show=True)
    frames = int(frames)
    if frames > n - 1:
        raise _Truncated(f"the header says {frames} frames but only {n - 1} tokens follow")
    counts = np.zeros(frames, np.int64)
    count_pos = np.full(frames, n, np.int64)  # unset entries sort after every position
    body_pos: list[int] = []
    pos = 1
    try:
        # One step per frame: bodies are assumed to be 311 tokens; the joint counts are checked
        # afterwards, and a wrong one is reported before whatever misreading it caused.
        for f in range(frames):
            if pos >= n:
                raise _Truncated(f"frame {f} of {frames}: the body count is missing")
            bodies = vals[pos]
            if not (0 <= bodies < _INT64_LIMIT and bodies == int(bodies)):
                raise _TokenError(pos, f"frame {f}: body count must be a non-negative integer, got", show=True)
            bodies = int(bodies)
            counts[f], count_pos[f] = bodies, pos
            end = pos + 1 + bodies * BODY_TOKENS
            if end > n:
                complete = (n - pos - 1) // BODY_TOKENS
                body_pos.extend(range(pos + 1, pos + 1 + complete * BODY_TOKENS, BODY_TOKENS))
                cut = pos + 1 + complete * BODY_TOKENS
                lines = max(0, (n - cut - HEADER_TOKENS - 1) // JOINT_TOKENS)
                if cut + HEADER_TOKENS < n - 1:
                    body_pos.append(cut)  # its joint count is there (and not the cut last token)
                raise _Truncated(f"frame {f} of {frames}, body {complete} of {bodies}: "
                                 + (f"{lines} of {NUM_JOINTS} joint lines" if cut + HEADER_TOKENS < n
                                    else "the body header is cut"))
            body_pos.extend(range(pos + 1, end, BODY_TOKENS))
            pos = end
        if pos != n:
            raise _TokenError(pos, f"data after the last frame ({n - pos} extra tokens)")
    except (_Truncated, _TokenError):
        _check_joint_counts(values, body_pos, count_pos)
        raise
    _check_joint_counts(values, body_pos, count_pos)

    starts = np.asarray(body_pos, dtype=np.int64)
    records = len(starts)
    window = np.lib.stride_tricks.sliding_window_view
    joint_tokens = NUM_JOINTS * JOINT_TOKENS
    if records:  # one copy of each body's joint block, one of its header
        joints = window(values, joint_tokens)[starts + HEADER_TOKENS + 1].reshape(records, NUM_JOINTS, JOINT_TOKENS)
        header = window(values, HEADER_TOKENS)[starts]
    else:
        joints = np.empty((0, NUM_JOINTS, JOINT_TOKENS), np.float64)
        header = np.empty((0, HEADER_TOKENS), np.float64)

    # Integer syntax and exact values: the frame count, body counts, joint counts and bodyIDs.
    exact = tokens.ints(np.concatenate([[0], count_pos, starts + HEADER_TOKENS, starts]).astype(np.int64))
    body_id = exact[1 + frames + records:]
    _check_int_values(header[:, _HEADER_INT_COLS], starts[:, None] + np.asarray(_HEADER_INT_COLS),
                      [HEADER_FIELDS[c] for c in _HEADER_INT_COLS])
    state = joints[:, :, JOINT_TOKENS - 1]
    state_pos = starts[:, None] + HEADER_TOKENS + 1 + np.arange(NUM_JOINTS) * JOINT_TOKENS + JOINT_TOKENS - 1
    bad = ~((state == 2.0) | (state == 1.0) | (state == 0.0))
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise _TokenError(int(state_pos[i, j]), f"joint {j}: jointTrackingState must be 0, 1 or 2, got "
                                                f"{_num(state[i, j])}")

    frame_of = np.repeat(np.arange(frames, dtype=np.int32), counts)
    first = np.cumsum(counts) - counts
    slot = (np.arange(records) - np.repeat(first, counts)).astype(np.int32)
    ints = header[:, _HEADER_INT_COLS].astype(np.int32)
    return NtuFile(name=name, n_frames=frames, body_counts=counts.astype(np.int32), frame=frame_of, slot=slot,
                   body_id=body_id, clipped_edges=ints[:, 0], hand_left_confidence=ints[:, 1],
                   hand_left_state=ints[:, 2], hand_right_confidence=ints[:, 3], hand_right_state=ints[:, 4],
                   is_restricted=ints[:, 5], tracking_state=ints[:, 6], lean=header[:, 7:9].copy(), joints=joints)


def _check_joint_counts(values: np.ndarray, body_pos: list[int], count_pos: np.ndarray) -> None:
    """Raise for the first body whose joint count is not 25 (``count_pos``: the frames' count tokens)."""
    if not body_pos:
        return
    starts = np.asarray(body_pos, dtype=np.int64)
    joint_counts = values[starts + HEADER_TOKENS]
    bad = np.flatnonzero(joint_counts != NUM_JOINTS)
    if len(bad):
        start = int(starts[bad[0]])
        f = int(np.searchsorted(count_pos, start)) - 1
        b = (start - int(count_pos[f]) - 1) // BODY_TOKENS
        raise _TokenError(start + HEADER_TOKENS, f"frame {f}, body {b}: wrong joint count "
                                                 f"{_num(joint_counts[bad[0]])} (expected {NUM_JOINTS})")


def _check_int_values(x: np.ndarray, pos: np.ndarray, names: list[str]) -> None:
    """Raise for the first value of ``x`` (columns ``names``) that is not an int32 integer."""
    ok = np.isfinite(x) & (x == np.trunc(x)) & (np.abs(x) < _INT32_LIMIT)
    if not ok.all():
        i, j = np.argwhere(~ok)[0]
        raise _TokenError(int(pos[i, j]), f"{names[j]} must be an integer, got {_num(x[i, j])}")


def _num(v: float) -> str:
    v = float(v)
    return str(int(v)) if np.isfinite(v) and v == int(v) else repr(v)


# -- actors --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Tracking:
    """Actors found in a file: ``records[p, t]`` is the record index of actor p in frame t (-1: absent)."""

    records: np.ndarray  # (P, T) int64
    record_valid: np.ndarray  # (N,) bool: finite xyz and no (0, 0, 0) joint
    actor_ids: list[list[int]]  # bodyIDs making up each actor, in the order they joined
    noise_ids: list[int]  # tracks dropped as noise bodies
    extra_ids: list[int]  # tracks dropped because max_actors actors overlapped them
    duplicates: int  # records dropped because their bodyID was listed twice in a frame
    motion: dict[int, float]  # bodyID -> motion variance

    @property
    def valid(self) -> np.ndarray:
        """(P, T) bool: the actor is present with a valid record."""
        return (self.records >= 0) & self.record_valid[np.maximum(self.records, 0)]


def track_actors(ntu: NtuFile, *, max_actors: int = MAX_ACTORS, drop_noise: bool = True,
                 merge_disjoint: bool = True) -> Tracking:
    """Assign body records to at most ``max_actors`` actors by bodyID (see the module docstring)."""
    xyz = ntu.xyz
    T, N = ntu.n_frames, ntu.n_records
    record_valid = np.isfinite(xyz).all(axis=(1, 2)) & ~(xyz == 0).all(axis=2).any(axis=1)
    if N == 0:
        return Tracking(np.full((0, T), -1, np.int64), record_valid, [], [], [], 0, {})
    ids, first, inverse = np.unique(ntu.body_id, return_index=True, return_inverse=True)
    by_track = np.argsort(inverse, kind="stable")  # records grouped by track, in file order
    groups = np.split(by_track, np.cumsum(np.bincount(inverse, minlength=len(ids)))[:-1])
    tracks, duplicates = [], 0
    for k in np.argsort(first, kind="stable"):
        recs = groups[k]
        _, keep = np.unique(ntu.frame[recs], return_index=True)  # first record per frame
        duplicates += len(recs) - len(keep)
        recs = recs[np.sort(keep)]
        good = recs[record_valid[recs]]
        motion = float(xyz[good].var(axis=0).sum()) if len(good) else 0.0
        noise = False
        if len(good):
            spread = xyz[good].max(axis=1) - xyz[good].min(axis=1)  # (n, 3)
            flat = spread[:, 0] > NOISE_SPREAD_RATIO * spread[:, 1]
            noise = float(flat.mean()) > NOISE_FRAME_FRACTION
        tracks.append((int(ids[k]), recs, motion, noise))
    noise_ids: list[int] = []
    if drop_noise and any(not t[3] for t in tracks):
        noise_ids = [t[0] for t in tracks if t[3]]
        tracks = [t for t in tracks if not t[3]]
    order = sorted(range(len(tracks)), key=lambda i: -tracks[i][2])  # stable: ties keep first appearance
    slots: list[np.ndarray] = []
    actor_ids: list[list[int]] = []
    extra_ids: list[int] = []
    for i in order:
        body, recs, _, _ = tracks[i]
        frames = ntu.frame[recs]
        target = None
        for s, row in enumerate(slots):
            if merge_disjoint and (row[frames] < 0).all():
                target = s
                break
        if target is None and len(slots) < max_actors:
            slots.append(np.full(T, -1, np.int64))
            actor_ids.append([])
            target = len(slots) - 1
        if target is None:
            extra_ids.append(body)
            continue
        slots[target][frames] = recs
        actor_ids[target].append(body)
    records = np.stack(slots) if slots else np.full((0, T), -1, np.int64)
    return Tracking(records, record_valid, actor_ids, noise_ids, extra_ids, duplicates,
                    {t[0]: t[2] for t in tracks})


# -- clip records --------------------------------------------------------------------------------
def read_ntu(path: str | os.PathLike, root: str | os.PathLike | None = None, *, backend: str | None = None,
             max_actors: int = MAX_ACTORS, drop_noise: bool = True, merge_disjoint: bool = True) -> ClipRecord:
    """Read one ``.skeleton`` file into a validated ``ClipRecord``.

    ``root`` is the source root: ``provenance.path`` is the path relative to it (default: the
    file name). The file name must be a sample name (``NtuNameError`` otherwise)."""
    path = os.fspath(path)
    rel = os.path.relpath(path, os.fspath(root)) if root is not None else os.path.basename(path)
    with open(path, "rb") as f:
        data = f.read()
    return read_ntu_bytes(data, path, rel=rel, backend=backend, max_actors=max_actors, drop_noise=drop_noise,
                          merge_disjoint=merge_disjoint)


def read_ntu_bytes(data: bytes, name: str, *, rel: str | None = None, backend: str | None = None,
                   max_actors: int = MAX_ACTORS, drop_noise: bool = True, merge_disjoint: bool = True) -> ClipRecord:
    """``read_ntu`` on bytes already read; ``name`` is the file's path or name (for the sample
    fields and messages), ``rel`` its path relative to the source root."""
    fields = parse_ntu_name(name)
    ntu = parse_skeleton_bytes(data, name, backend=backend)
    tracking = track_actors(ntu, max_actors=max_actors, drop_noise=drop_noise, merge_disjoint=merge_disjoint)
    records, valid = tracking.records, tracking.valid
    present = records >= 0
    index = np.maximum(records, 0)

    def gather(arr: np.ndarray, fill: float | int, dtype) -> np.ndarray:
        out = arr[index].astype(dtype)
        out[~present] = fill
        return out

    joints = gather(ntu.xyz, np.nan, np.float32)
    channels = {"depth_xy": gather(ntu.depth_xy, np.nan, np.float32),
                "color_xy": gather(ntu.color_xy, np.nan, np.float32),
                "orientation": gather(ntu.orientation, np.nan, np.float32),
                "tracking_state": gather(ntu.joint_tracking_state[..., None], 0, np.int8)}
    notes = [f"actor {p}: bodyIDs {ids}" for p, ids in enumerate(tracking.actor_ids)]
    if tracking.noise_ids:
        notes.append(f"dropped noise bodies (Y spread < {1 / NOISE_SPREAD_RATIO:.2f} x X spread in most frames): "
                     f"{tracking.noise_ids}")
    if tracking.extra_ids:
        notes.append(f"dropped bodies beyond {max_actors} actors: {tracking.extra_ids}")
    if tracking.duplicates:
        notes.append(f"dropped {tracking.duplicates} records whose bodyID was listed twice in a frame")
    empty = int((ntu.body_counts == 0).sum())
    if empty:
        notes.append(f"{empty} frames list no body")
    source_meta = {"setup": fields.setup, "camera": fields.camera, "performer": fields.performer,
                   "replication": fields.replication, "subject": fields.performer, "view": fields.camera,
                   "action": fields.action, "two_person": fields.two_person, "in_ntu60": fields.in_ntu60,
                   "body_ids": tracking.actor_ids,
                   "max_bodies_per_frame": int(ntu.body_counts.max()) if ntu.n_frames else 0}
    record = ClipRecord(
        clip_id=fields.name, source=SOURCE, fps=FPS, skeleton=SKELETON, joints=joints, valid=valid, frame=FRAME,
        source_meta=source_meta,
        labels=[{"space": LABEL_SPACE, "id": fields.action, "name": class_name(fields.action)}],
        provenance={"path": (rel if rel is not None else os.path.basename(name)).replace(os.sep, "/"),
                    "digest": hashlib.sha256(data).hexdigest(), "frame_range": [0, ntu.n_frames], "notes": notes},
        channels=channels)
    return record.validate()
