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
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from schemas.clip import ClipRecord
from stages.readers.errors import ReaderError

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

# Name fields and ranges (sources.md §1.1): setup S001-S032, camera C001-C003, replication R001-R002,
# action A001-A120; performers are 001-106 in NTU-120 [S], so only >= 1 is enforced.
_NAME_RE = re.compile(r"S(\d{3})C(\d{3})P(\d{3})R(\d{3})A(\d{3})")
_NAME_HELP = "expected SsssCcccPpppRrrrAaaa, e.g. S001C002P003R002A013"
NTU60_SETUPS = range(1, 18)
NTU60_ACTIONS = range(1, 61)

# Two-person (interaction) classes: A050-A060 and A106-A120 (sources.md §1.1, from
# skelemoa/mugl:data_preprocessing/make_dataset2persons.py ``person_2_cls``).
TWO_PERSON_ACTIONS: frozenset[int] = frozenset(range(50, 61)) | frozenset(range(106, 121))

# Class names, 1-based, verbatim (typos included) from the official list: shahroudy/NTURGB-D
# README.md, "Action Classes" (commit 05a0b29). A1-A60 are NTU RGB+D, A1-A120 NTU RGB+D 120.
CLASS_NAMES: dict[int, str] = {
    1: 'drink water',
    2: 'eat meal/snack',
    3: 'brushing teeth',
    4: 'brushing hair',
    5: 'drop',
    6: 'pickup',
    7: 'throw',
    8: 'sitting down',
    9: 'standing up (from sitting position)',
    10: 'clapping',
    11: 'reading',
    12: 'writing',
    13: 'tear up paper',
    14: 'wear jacket',
    15: 'take off jacket',
    16: 'wear a shoe',
    17: 'take off a shoe',
    18: 'wear on glasses',
    19: 'take off glasses',
    20: 'put on a hat/cap',
    21: 'take off a hat/cap',
    22: 'cheer up',
    23: 'hand waving',
    24: 'kicking something',
    25: 'put something inside pocket / take out something from pocket',
    26: 'hopping (one foot jumping)',
    27: 'jump up',
    28: 'make a phone call/answer phone',
    29: 'playing with phone/tablet',
    30: 'typing on a keyboard',
    31: 'pointing to something with finger',
    32: 'taking a selfie',
    33: 'check time (from watch)',
    34: 'rub two hands together',
    35: 'nod head/bow',
    36: 'shake head',
    37: 'wipe face',
    38: 'salute',
    39: 'put the palms together',
    40: 'cross hands in front (say stop)',
    41: 'sneeze/cough',
    42: 'staggering',
    43: 'falling',
    44: 'touch head (headache)',
    45: 'touch chest (stomachache/heart pain)',
    46: 'touch back (backache)',
    47: 'touch neck (neckache)',
    48: 'nausea or vomiting condition',
    49: 'use a fan (with hand or paper)/feeling warm',
    50: 'punching/slapping other person',
    51: 'kicking other person',
    52: 'pushing other person',
    53: 'pat on back of other person',
    54: 'point finger at the other person',
    55: 'hugging other person',
    56: 'giving something to other person',
    57: "touch other person's pocket",
    58: 'handshaking',
    59: 'walking towards each other',
    60: 'walking apart from each other',
    61: 'put on headphone',
    62: 'take off headphone',
    63: 'shoot at the basket',
    64: 'bounce ball',
    65: 'tennis bat swing',
    66: 'juggling table tennis balls',
    67: 'hush (quite)',
    68: 'flick hair',
    69: 'thumb up',
    70: 'thumb down',
    71: 'make ok sign',
    72: 'make victory sign',
    73: 'staple book',
    74: 'counting money',
    75: 'cutting nails',
    76: 'cutting paper (using scissors)',
    77: 'snapping fingers',
    78: 'open bottle',
    79: 'sniff (smell)',
    80: 'squat down',
    81: 'toss a coin',
    82: 'fold paper',
    83: 'ball up paper',
    84: 'play magic cube',
    85: 'apply cream on face',
    86: 'apply cream on hand back',
    87: 'put on bag',
    88: 'take off bag',
    89: 'put something into a bag',
    90: 'take something out of a bag',
    91: 'open a box',
    92: 'move heavy objects',
    93: 'shake fist',
    94: 'throw up cap/hat',
    95: 'hands up (both hands)',
    96: 'cross arms',
    97: 'arm circles',
    98: 'arm swings',
    99: 'running on the spot',
    100: 'butt kicks (kick backward)',
    101: 'cross toe touch',
    102: 'side kick',
    103: 'yawn',
    104: 'stretch oneself',
    105: 'blow nose',
    106: 'hit other person with something',
    107: 'wield knife towards other person',
    108: 'knock over other person (hit with body)',
    109: 'grab other person’s stuff',
    110: 'shoot at other person with a gun',
    111: 'step on foot',
    112: 'high-five',
    113: 'cheers and drink',
    114: 'carry something with other person',
    115: 'take a photo of other person',
    116: 'follow other person',
    117: 'whisper in other person’s ear',
    118: 'exchange things with other person',
    119: 'support somebody with one’s hand (someone is sick, help him to walk)',
    120: 'finger-guessing game (playing rock-paper-scissors)',
}

# Standard splits (sources.md §1.1, as in the st-gcn-style ntu_gendata loaders).
NTU60_XSUB_TRAIN_SUBJECTS: frozenset[int] = frozenset(
    {1, 2, 4, 5, 8, 9, 13, 14, 15, 16, 17, 18, 19, 25, 27, 28, 31, 34, 35, 38})
NTU120_XSUB_TRAIN_SUBJECTS: frozenset[int] = NTU60_XSUB_TRAIN_SUBJECTS | frozenset(
    {45, 46, 47, 49, 50, 52, 53, 54, 55, 56, 57, 58, 59, 70, 74, 78, 80, 81, 82, 83, 84, 85, 86, 89, 91, 92, 93,
     94, 95, 97, 98, 100, 103})
NTU60_XVIEW_TRAIN_CAMERAS: frozenset[int] = frozenset({2, 3})

_WS = b"\t\n\x0b\x0c\r "  # ASCII whitespace, the same set for pyarrow, numpy and bytes.split
_NONWS_RE = re.compile(rb"[^\t\n\x0b\x0c\r ]")
_TOKEN_END_RE = re.compile(rb"[^\t\n\x0b\x0c\r ][\t\n\x0b\x0c\r ]")
_INT_RE = re.compile(rb"-?[0-9]+")
_CHUNK = 1 << 20  # bytes per pyarrow conversion slice
_INT64_MIN, _INT64_MAX = -(1 << 63), (1 << 63) - 1
_INT32_LIMIT = float(1 << 31)
_INT64_LIMIT = float(1 << 62)


# -- errors --------------------------------------------------------------------------------------
class NtuFormatError(ReaderError):
    """A malformed NTU ``.skeleton`` file; the message names the file, the byte offset and line, and why."""


class NtuNameError(NtuFormatError):
    """A sample name that does not follow SsssCcccPpppRrrrAaaa (or is out of range)."""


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


# -- names, classes, splits ----------------------------------------------------------------------
@dataclass(frozen=True)
class NtuName:
    """The fields of a sample name, 1-based as written in the name."""

    setup: int
    camera: int
    performer: int
    replication: int
    action: int

    @property
    def name(self) -> str:
        return (f"S{self.setup:03d}C{self.camera:03d}P{self.performer:03d}"
                f"R{self.replication:03d}A{self.action:03d}")

    @property
    def in_ntu60(self) -> bool:
        return self.setup in NTU60_SETUPS and self.action in NTU60_ACTIONS

    @property
    def two_person(self) -> bool:
        return self.action in TWO_PERSON_ACTIONS


def parse_ntu_name(name: str | os.PathLike) -> NtuName:
    """``"S001C002P003R002A013"`` -> NtuName(setup=1, camera=2, performer=3, replication=2, action=13).

    A path or a ``.skeleton`` file name is accepted (only the last component, without the
    suffix, is used). Raises ``NtuNameError`` naming the input and the reason."""
    text = os.fspath(name)
    base = os.path.basename(text)
    stem = base[:-len(".skeleton")] if base.endswith(".skeleton") else base
    m = _NAME_RE.fullmatch(stem)
    if m is None:
        raise NtuNameError(f"{text}: malformed NTU sample name {stem!r} ({_NAME_HELP})")
    setup, camera, performer, replication, action = (int(g) for g in m.groups())
    for what, value, allowed in (("setup S", setup, range(1, 33)), ("camera C", camera, range(1, 4)),
                                 ("performer P", performer, range(1, 1000)),
                                 ("replication R", replication, range(1, 3)), ("action A", action, range(1, 121))):
        if value not in allowed:
            raise NtuNameError(f"{text}: {what} is {value:03d}, expected {allowed.start:03d}-{allowed.stop - 1:03d}")
    return NtuName(setup, camera, performer, replication, action)


def _fields(name: str | os.PathLike | NtuName) -> NtuName:
    return name if isinstance(name, NtuName) else parse_ntu_name(name)


def is_two_person(action: int) -> bool:
    """True for the interaction classes A050-A060 and A106-A120."""
    return int(action) in TWO_PERSON_ACTIONS


def class_name(action: int) -> str:
    """The official name of 1-based class ``action`` (``"A%03d"`` outside 1-120)."""
    return CLASS_NAMES.get(int(action), f"A{int(action):03d}")


def _ntu60(name: str | os.PathLike | NtuName, protocol: str) -> NtuName:
    f = _fields(name)
    if not f.in_ntu60:
        raise ValueError(f"{f.name}: not an NTU-60 sample (setup 001-017, action 001-060), so not in {protocol}")
    return f


def ntu60_xsub_split(name: str | os.PathLike | NtuName) -> str:
    """NTU-60 cross-subject: ``"train"`` for the 20 training performers, else ``"test"``."""
    return "train" if _ntu60(name, "ntu60_xsub").performer in NTU60_XSUB_TRAIN_SUBJECTS else "test"


def ntu60_xview_split(name: str | os.PathLike | NtuName) -> str:
    """NTU-60 cross-view: cameras 2 and 3 train, camera 1 tests."""
    return "train" if _ntu60(name, "ntu60_xview").camera in NTU60_XVIEW_TRAIN_CAMERAS else "test"


def ntu120_xsub_split(name: str | os.PathLike | NtuName) -> str:
    """NTU-120 cross-subject: the 53 training performers train, the rest test."""
    return "train" if _fields(name).performer in NTU120_XSUB_TRAIN_SUBJECTS else "test"


def ntu120_xset_split(name: str | os.PathLike | NtuName) -> str:
    """NTU-120 cross-setup: even setup ids train, odd ones test."""
    return "train" if _fields(name).setup % 2 == 0 else "test"


SPLITS = {"ntu60_xsub": ntu60_xsub_split, "ntu60_xview": ntu60_xview_split,
          "ntu120_xsub": ntu120_xsub_split, "ntu120_xset": ntu120_xset_split}


def ntu_split(name: str | os.PathLike | NtuName, protocol: str) -> str:
    """``"train"`` or ``"test"`` under ``protocol`` (one of ``SPLITS``)."""
    try:
        fn = SPLITS[protocol]
    except KeyError:
        raise ValueError(f"unknown NTU split protocol {protocol!r}; known: {', '.join(SPLITS)}") from None
    return fn(name)


# -- missing-skeleton lists ---------------------------------------------------------------------
def load_missing_list(path: str | os.PathLike) -> frozenset[str]:
    """The sample names of an official ``*_samples_with_missing_skeletons.txt`` list.

    The files have 3 header lines (two sentences and a blank line) before one name per line
    (sources.md §1.4). Blank lines are ignored; any other line must be a valid sample name
    (``NtuNameError`` naming the file and line otherwise)."""
    path = os.fspath(path)
    with open(path, "rb") as f:
        lines = f.read().decode("ascii", errors="replace").splitlines()
    if len(lines) < 3:
        raise NtuNameError(f"{path}: line {len(lines) + 1}: truncated missing-skeleton list "
                           f"(expected 3 header lines before the names)")
    names = []
    for number, line in enumerate(lines[3:], start=4):
        line = line.strip()
        if not line:
            continue
        try:
            parse_ntu_name(line)
        except NtuNameError as e:
            raise NtuNameError(f"{path}: line {number}: {e}") from None
        names.append(line)
    return frozenset(names)


def filter_missing(names: Iterable[str | os.PathLike], missing: Iterable[str] = (), *,
                   skip_missing: bool = True) -> list[str]:
    """``names`` (paths or sample names), without those whose sample is in ``missing`` when
    ``skip_missing`` (all of them otherwise), in the given order."""
    items = [os.fspath(n) for n in names]
    if not skip_missing:
        return items
    drop = frozenset(missing)
    return [n for n in items if _stem(n) not in drop]


def list_samples(root: str | os.PathLike, missing: Iterable[str] = (), *, skip_missing: bool = True) -> list[str]:
    """Every ``*.skeleton`` under ``root`` (recursively), as sorted paths relative to ``root`` with
    ``/`` separators, skipping the samples named in ``missing`` when ``skip_missing``."""
    root = os.fspath(root)
    found = []
    for folder, _dirs, files in os.walk(root):
        for fn in files:
            if fn.endswith(".skeleton"):
                found.append(os.path.relpath(os.path.join(folder, fn), root).replace(os.sep, "/"))
    return filter_missing(sorted(found), missing, skip_missing=skip_missing)


def _stem(path: str) -> str:
    base = os.path.basename(path)
    return base[:-len(".skeleton")] if base.endswith(".skeleton") else base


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
