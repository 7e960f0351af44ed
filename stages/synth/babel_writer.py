"""Synthetic BABEL release over given AMASS clips, in the real files' exact layout and quirks.

Writes ``root/babel/babel_v1.0_release/{train,val,test,extra_train,extra_val}.json`` plus
``root/babel/action_label_2_idx.json`` and ``root/babel/featp_2_fps.json`` (BABEL keeps those two
in ``action_recognition/data``). Key sets, key order, value types and formatting are the real
ones (sources.md §4.1; 2-space indent, no trailing newline, whole-second times as ints). Quirks
included: frame_ann null on some dense sequences, act_cat null on some labels, categories not in
the label index ("transition"), test.json with raw_label/proc_label/act_cat withheld, the last
end_t past dur by 0.001-0.004 s, overlapping and unsorted segments, a zero-length segment, extra
files with several annotators per sequence and null frame_anns. Same clips and seed, same bytes.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from stages.readers.babel import DEFAULT_FOLDERS, amass_rel_path

RELEASE = "babel_v1.0_release"
DENSE_SPLITS = ("train", "val", "test")
FILES = ("train", "val", "test", "extra_train", "extra_val")
URL = "https://babel-renders.s3.eu-central-1.amazonaws.com/{sid:06d}.mp4"  # the real url pattern
# Real BABEL category names, in their real relative frequency order (action_label_2_idx.json:
# walk 0, stand 1, hand movements 2, turn 3, arm movements 5, t pose 6, step 7, raising body part 9,
# jump 16, sit 18, run 21, throw 23, lowering body part 27, wave 39).
CATEGORIES = ("walk", "stand", "hand movements", "turn", "arm movements", "t pose", "step", "raising body part",
              "jump", "sit", "run", "throw", "lowering body part", "wave")
# Procedural action -> (raw_label, proc_label, act_cat) wordings, one per annotator.
ACTION_LABELS: dict[str, tuple[tuple[str, str, list[str]], ...]] = {
    "walk": (("walking forward", "walk forward", ["walk"]), ("walk", "walk", ["walk"]),
             ("take steps forward", "take step forward", ["walk", "step"])),
    "jump": (("jumping in place", "jump in place", ["jump"]), ("jump", "jump", ["jump"]),
             ("hop up", "hop up", ["jump"])),
    "sit": (("sitting down", "sit down", ["sit", "lowering body part"]), ("sit", "sit", ["sit"]),
            ("lower body to sit", "lower body to sit", ["lowering body part", "sit"])),
    "throw": (("throwing a ball", "throw ball", ["throw", "arm movements"]), ("throw", "throw", ["throw"]),
              ("throw something", "throw something", ["throw"])),
    "arm_raise": (("raising both arms", "raise both arm", ["raising body part", "arm movements"]),
                  ("raise arms", "raise arm", ["arm movements", "raising body part"]),
                  ("lift arms up", "lift arm up", ["raising body part"])),
    "wave": (("waving right hand", "wave right hand", ["wave", "hand movements"]), ("wave", "wave", ["wave"]),
             ("wave hello", "wave hello", ["wave", "hand movements"])),
}
_START = (("t pose", "t pose", ["t pose"]), ("standing", "stand", ["stand"]))
_END = ("stand still", "stand still", ["stand"])
_TURN = ("turn around", "turn around", ["turn"])
_NO_CATEGORY = ("warm up routine", "warm up routine", None)  # seq-level labels with null act_cat exist [V]


_SHORT_NAMES = {folder: short for short, folder in DEFAULT_FOLDERS.items()}


def _short_name(folder: str) -> str:
    """BABEL short name of an AMASS folder (DEFAULT_FOLDERS reversed; else the folder itself,
    as BABEL does for CMU, KIT, ...)."""
    return _SHORT_NAMES.get(folder, folder)


def _t(seconds: float) -> float | int:
    """A time as BABEL writes it: 3 decimals, whole values as ints."""
    value = round(float(seconds), 3)
    return int(value) if value.is_integer() else value


class _Ids:
    """uuid4 strings drawn from the generator (deterministic)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self) -> str:
        return str(uuid.UUID(bytes=self.rng.bytes(16), version=4))


def _label(text: tuple[str, str, list[str] | None], seg_id: str, withheld: bool,
           times: tuple[float, float] | None = None) -> dict[str, Any]:
    raw, proc, cats = (None, None, None) if withheld else text
    label: dict[str, Any] = {"raw_label": raw, "proc_label": proc, "seg_id": seg_id,
                             "act_cat": list(cats) if cats is not None else None}
    if times is not None:
        label["start_t"], label["end_t"] = _t(times[0]), _t(times[1])
    return label


def _annotation(ids: _Ids, annotator: str, labels: list[dict[str, Any]]) -> dict[str, Any]:
    return {"babel_lid": ids(), "anntr_id": annotator, "mul_act": len(labels) > 1, "labels": labels}


def _frame_labels(action: str, variant: int, dur: float, j: int, rng: np.random.Generator, ids: _Ids,
                  withheld: bool) -> list[dict[str, Any]]:
    """Start pose, the action, a turn or transition overlapping its end, a closing stand whose
    end_t may pass ``dur``; written in a shuffled (never sorted) order."""
    t1 = dur * float(rng.uniform(0.1, 0.2))
    t2 = dur * float(rng.uniform(0.75, 0.9))
    end = dur + (float(rng.integers(1, 5)) / 1000 if j % 3 == 0 else 0.0)
    over = (t2 - 0.2 * (t2 - t1), min(t2 + 0.1 * (dur - t2), dur))
    transition = ("transition", "transition", None if j % 2 == 0 else ["transition"])  # not in the index
    spans = [(_START[j % 2], (0.0, t1)), (ACTION_LABELS[action][variant], (t1, t2)), (_END, (t2, end)),
             (_TURN if j % 4 < 2 else transition, over)]
    if j % 5 == 2:
        spans.append((_END, (t2, t2)))  # a zero-length segment (one exists in the real test.json)
    labels = [_label(text, ids(), withheld, times) for text, times in spans]
    shuffled = [labels[int(k)] for k in rng.permutation(len(labels))]
    times = [(lab["start_t"], lab["end_t"]) for lab in shuffled]
    return shuffled[::-1] if times == sorted(times) else shuffled


def _seq_labels(action: str, variant: int, j: int, ids: _Ids, withheld: bool) -> list[dict[str, Any]]:
    texts = [ACTION_LABELS[action][variant]] + ([_END] if j % 2 else []) + ([_NO_CATEGORY] if j % 3 == 1 else [])
    return [_label(text, ids(), withheld) for text in texts]


def _dense_entry(clip: dict[str, Any], j: int, test: bool, rng: np.random.Generator, ids: _Ids,
                 annotators: list[str]) -> dict[str, Any]:
    dur, action = clip["dur"], clip["action"]
    seq_ann = _annotation(ids, annotators[j % len(annotators)], _seq_labels(action, 0, j, ids, test))
    frame_ann = None
    if j % 3 != 1:  # frame_ann null on a third (762 of 2084 in the real test.json)
        frame_ann = _annotation(ids, annotators[(j + 1) % len(annotators)],
                                _frame_labels(action, 0, dur, j, rng, ids, test))
    return {"babel_sid": clip["sid"], "url": URL.format(sid=clip["sid"]), "feat_p": clip["feat_p"], "dur": dur,
            "seq_ann": seq_ann, "frame_ann": frame_ann}


def _extra_entry(clip: dict[str, Any], j: int, rng: np.random.Generator, ids: _Ids,
                 annotators: list[str]) -> dict[str, Any]:
    """Several annotators' sequence labels; frame_anns null except on every other extra sequence."""
    dur, action = clip["dur"], clip["action"]
    n_seq = 1 + (j // 2) % 3
    seq_anns = [_annotation(ids, annotators[(j + 2 + k) % len(annotators)],
                            _seq_labels(action, k % 3, j + k, ids, False)) for k in range(n_seq)]
    frame_anns = None
    if j % 4 == 0:
        n_frame = 1 if j % 8 == 0 else 4  # the real extra_val has lists of 1 and 4
        frame_anns = [_annotation(ids, annotators[(j + 3 + k) % len(annotators)],
                                  _frame_labels(action, k % 3, dur, j + k, rng, ids, False)) for k in range(n_frame)]
    return {"babel_sid": clip["sid"], "url": URL.format(sid=clip["sid"]), "feat_p": clip["feat_p"], "dur": dur,
            "seq_anns": seq_anns, "frame_anns": frame_anns}


def _write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(json.dumps(obj, indent=2).encode("ascii"))


def synth_babel(root: Path, amass_clips: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """A BABEL release over ``amass_clips`` (dicts: ``rel`` under the AMASS root, e.g.
    "CMU/01/01_01_poses.npz", ``fps``, ``frames``, ``action`` (a ``stages.synth.motion`` single
    action); ``dataset`` is not needed). Clips are taken in ``rel`` order and cycle through
    train, val, test, train; about half the train/val ones also get extra_* entries. Returns
    {"folder", "files": {file: sequences}, "sequences", "label_index", "featp_2_fps"}."""
    rng = np.random.default_rng(seed)
    ids = _Ids(rng)
    annotators = [ids() for _ in range(6)]
    clips = sorted(amass_clips, key=lambda c: c["rel"])
    sids = sorted(int(s) for s in rng.choice(np.arange(1, 13400), size=len(clips), replace=False))
    planned = []
    for clip, sid in zip(clips, sids):
        if clip["action"] not in ACTION_LABELS:
            raise ValueError(f"{clip['rel']}: no BABEL labels for action {clip['action']!r} "
                             f"(known: {', '.join(ACTION_LABELS)})")
        rel = clip["rel"]
        folder = rel.split("/", 1)[0]
        feat_p = f"{_short_name(folder)}/{rel}"
        if amass_rel_path(feat_p, where=rel) != rel:
            raise ValueError(f"{rel}: not a clean AMASS-relative path")
        fps, frames = float(clip["fps"]), int(clip["frames"])
        if not (fps > 0 and frames > 0):
            raise ValueError(f"{rel}: fps and frames must be positive, got {fps}, {frames}")
        planned.append({"sid": sid, "feat_p": feat_p, "fps": fps, "dur": round(frames / fps, 2),
                        "action": clip["action"]})
    files: dict[str, dict[str, Any]] = {name: {} for name in FILES}
    position = dict.fromkeys(DENSE_SPLITS, 0)
    for i, clip in enumerate(planned):
        split = ("train", "val", "test", "train")[i % 4]
        j = position[split]
        position[split] += 1
        files[split][str(clip["sid"])] = _dense_entry(clip, j, split == "test", rng, ids, annotators)
        if split != "test" and j % 2 == 0:
            files[f"extra_{split}"][str(clip["sid"])] = _extra_entry(clip, j, rng, ids, annotators)
    folder = root / "babel" / RELEASE
    for name, entries in files.items():
        keys = list(entries)
        _write_json(folder / f"{name}.json", {keys[k]: entries[keys[k]] for k in rng.permutation(len(keys))})
    order = rng.permutation(len(planned))
    _write_json(root / "babel" / "featp_2_fps.json", {planned[k]["feat_p"]: planned[k]["fps"] for k in order})
    _write_json(root / "babel" / "action_label_2_idx.json", {cat: i for i, cat in enumerate(CATEGORIES)})
    return {"folder": str(folder), "files": {name: len(entries) for name, entries in files.items()},
            "sequences": len(planned), "label_index": str(root / "babel" / "action_label_2_idx.json"),
            "featp_2_fps": str(root / "babel" / "featp_2_fps.json")}
