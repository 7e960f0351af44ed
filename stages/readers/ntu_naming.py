"""NTU RGB+D sample names, action classes, standard splits and the missing-skeleton lists.

A sample name is ``SsssCcccPpppRrrrAaaa`` (setup, camera, performer, replication, action; 1-based
as written). Used by the ``.skeleton`` reader (``stages.readers.ntu``) and by anyone selecting
samples before reading them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass

from stages.readers.errors import ReaderError


# -- errors --------------------------------------------------------------------------------------
class NtuFormatError(ReaderError):
    """A malformed NTU ``.skeleton`` file; the message names the file, the byte offset and line, and why."""


class NtuNameError(NtuFormatError):
    """A sample name that does not follow SsssCcccPpppRrrrAaaa (or is out of range)."""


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
