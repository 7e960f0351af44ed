"""A synthetic HumanML3D release folder (``humanml3d/``) over given AMASS clips and HumanAct12 files.

Written as the real release lays it out (shared/docs/humanml3d_t2mgpt.md §2.2, §4.3-4.4):

* ``index.csv``: ``source_path,start_frame,end_frame,new_name``, LF, unquoted unless a path needs
  it; AMASS rows ``./pose_data/<rel without .npz>.npy`` with crops inside the clip's 20-fps,
  lead-in-trimmed length (one source can have several rows); HumanAct12 rows
  ``./pose_data/humanact12/humanact12/<NAME>.npy,0,-1``; rows in a shuffled order, ``new_name``
  ``000000.npy``, ``000001.npy``, ... in row order.
* ``texts/<id>.txt`` and ``texts/M<id>.txt``: ``caption#tokens#start#end`` lines, some with a
  sub-range in seconds, some with ``nan#nan`` (read as 0.0); the M file has left/right and
  clockwise/counterclockwise swapped in captions and tokens.
* ``train.txt``, ``val.txt``, ``test.txt``, ``train_val.txt``, ``all.txt``: sorted ids, an id and
  its M copy in the same split.

The captions and their tokens come from small templates per action (not spaCy). Everything derives
from ``seed``; the index is re-read with the reader's parser so the writer never produces a file
the reader refuses.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from stages.readers import humanml3d as hm
from stages.readers.humanact12 import COARSE_NAMES, parse_name
from stages.readers.paths import normalise_relative

# Caption templates per synthetic action (stages/synth/motion.py names); "{x}" is the HumanAct12 class.
_TEMPLATES: dict[str, tuple[str, ...]] = {
    "walk": ("a person walks forward and turns left.", "someone walks in a circle clockwise.",
             "a man takes a few steps forward."),
    "arm_raise": ("a person raises the right arm above the head.", "someone lifts the left hand up and lowers it."),
    "jump": ("a person jumps up in place.", "someone jumps forward and lands on the left foot."),
    "throw": ("a person throws a ball with the right hand.", "someone throws something forward."),
    "wave": ("a person waves with the left hand.", "someone waves hello with the right hand."),
    "sit": ("a person sits down on a chair.", "someone sits down slowly and leans to the right."),
}
_GENERIC = ("a person performs a {x} motion.", "someone does {x} and then turns counterclockwise.")
# word -> (token word, POS), spaCy-like: NOUN/VERB lemmatised except "left".
_LEXICON = {
    "a": ("a", "DET"), "the": ("the", "DET"), "person": ("person", "NOUN"), "someone": ("someone", "PRON"),
    "man": ("man", "NOUN"), "walks": ("walk", "VERB"), "turns": ("turn", "VERB"), "takes": ("take", "VERB"),
    "steps": ("step", "NOUN"), "raises": ("raise", "VERB"), "lifts": ("lift", "VERB"),
    "lowers": ("lower", "VERB"), "jumps": ("jump", "VERB"), "lands": ("land", "VERB"),
    "throws": ("throw", "VERB"), "waves": ("wave", "VERB"), "sits": ("sit", "VERB"), "leans": ("lean", "VERB"),
    "performs": ("perform", "VERB"), "does": ("do", "VERB"), "left": ("left", "ADJ"), "right": ("right", "ADJ"),
    "forward": ("forward", "ADV"), "clockwise": ("clockwise", "ADV"),
    "counterclockwise": ("counterclockwise", "ADV"), "and": ("and", "CCONJ"), "then": ("then", "ADV"),
    "in": ("in", "ADP"), "on": ("on", "ADP"), "with": ("with", "ADP"), "to": ("to", "ADP"), "up": ("up", "ADP"),
    "down": ("down", "ADP"), "above": ("above", "ADP"), "it": ("it", "PRON"), "few": ("few", "ADJ"),
    "slowly": ("slowly", "ADV"), "hello": ("hello", "INTJ"), "place": ("place", "NOUN"),
}
_SPLIT_SHARE = {"val": 0.05, "test": 0.15}  # about the real 730 / 2,192 of 14,614 (§4.3)
# Crop lengths (20-fps frames) when the clip allows: the loaders keep 40 <= T < 200 (§4.4), and
# the commonest real crop is 200 frames (10 s, the paper's cut: 4,967 of the 13,425 AMASS rows);
# shorter clips give shorter crops (>= 2).
_CROP_FRAMES = (40, 200)


def _tokens(caption: str) -> list[str]:
    """text_process.py's shape: hyphens removed, non-alphabetic tokens dropped, ``word/POS``."""
    words = re.findall(r"[A-Za-z]+|[^\sA-Za-z]+", caption.replace("-", ""))
    out = []
    for word in words:
        if word.isalpha():
            lemma, pos = _LEXICON.get(word.lower(), (word.lower(), "NOUN"))
            out.append(f"{lemma}/{pos}")
    return out


def _captions(action: str, rng: np.random.Generator) -> list[str]:
    templates = _TEMPLATES.get(action) or tuple(t.format(x=action.replace("_", " ")) for t in _GENERIC)
    count = int(rng.integers(1, len(templates) + 1))
    return [templates[i] for i in sorted(rng.choice(len(templates), size=count, replace=False))]


def _time_text(seconds: float) -> str:
    """Seconds floored to 0.1 s, written as Python/pandas ``%s`` writes a float (``3.5``)."""
    return repr(math.floor(float(seconds) * 10) / 10)


def _text_file(action: str, frames: int | None, rng: np.random.Generator) -> tuple[str, str]:
    """(``<id>.txt``, ``M<id>.txt``) contents; sub-ranges only when the clip length is known."""
    lines, mirrored = [], []
    for caption in _captions(action, rng):
        start = end = "0.0"
        roll = rng.random()
        if frames is not None and frames >= 100 and roll < 0.35:
            # A sub-range the loaders keep: at least 2.5 s (their window is 40 <= frames < 200).
            duration = (frames - 1) / hm.TARGET_FPS
            a = float(rng.uniform(0.0, duration - 2.5))
            start, end = _time_text(a), _time_text(min(duration, a + max(2.5, duration / 2)))
        elif roll > 0.9:
            start = end = "nan"
        tokens = _tokens(caption)
        mirror_tokens = [hm.mirror_caption(t) for t in tokens]
        lines.append(f"{caption}#{' '.join(tokens)}#{start}#{end}\n")
        mirrored.append(f"{hm.mirror_caption(caption)}#{' '.join(mirror_tokens)}#{start}#{end}\n")
    return "".join(lines), "".join(mirrored)


def _trimmed(clip: dict[str, Any]) -> tuple[str, int] | None:
    """(rel, 20-fps length after the lead-in trim) of one AMASS clip; None for an SMPL-X G file."""
    rel = normalise_relative(str(clip["rel"]), f"amass clip {clip['rel']!r}")
    if not rel.endswith(".npz"):
        raise ValueError(f"amass clip {rel!r}: expected a path ending in .npz")
    if clip.get("layout") == "smplx" or rel.endswith("_stageii.npz"):
        return None  # HumanML3D is built on the SMPL+H G files only
    dataset = rel.split("/")[0]
    if clip.get("dataset", dataset) != dataset:
        raise ValueError(f"amass clip {rel!r}: dataset {clip['dataset']!r} is not the path's first folder")
    frames_20 = len(range(0, int(clip["frames"]), hm.downsample_step(clip["fps"], f"amass clip {rel!r}")))
    return rel, frames_20 - hm.lead_in_frames(dataset)


def _amass_rows(clip: dict[str, Any], first: bool, rng: np.random.Generator,
                extra: float | None = None) -> list[dict[str, Any]]:
    """Index rows for one AMASS clip: crops inside its trimmed 20-fps length ([] if too short or
    not an SMPL+H G file). ``extra`` None: 2 crops for the first clip, else 1-3; otherwise
    1 + ``extra`` crops on average (the fraction drawn)."""
    trimmed_clip = _trimmed(clip)
    if trimmed_clip is None:
        return []
    rel, trimmed = trimmed_clip
    # One joint frame more than the loaders' 40-row minimum: the features have T - 1 rows.
    shortest, longest = _CROP_FRAMES[0] + 1, min(trimmed, _CROP_FRAMES[1])
    if trimmed < shortest:
        return []
    if extra is None:
        count = 2 if first else int(rng.integers(1, 4))
    else:
        count = 1 + int(extra) + int(rng.random() < extra - int(extra))
    rows = []
    for _ in range(count):
        length = int(rng.integers(shortest, longest + 1))
        start = int(rng.integers(0, trimmed - length + 1))
        rows.append({"source_path": f"./{hm.POSE_DATA}/{rel[:-len('.npz')]}.npy", "start": start,
                     "end": start + length, "action": str(clip.get("action", "motion")), "frames": length})
    return rows


def _extra_crops(clips: list[dict[str, Any]], amass_rows: int) -> float:
    """Mean crops beyond the first per usable clip (0..2) that make about ``amass_rows`` rows."""
    usable = 0
    for clip in clips:
        trimmed_clip = _trimmed(clip)
        usable += trimmed_clip is not None and trimmed_clip[1] >= _CROP_FRAMES[0] + 1
    return min(max((amass_rows - usable) / usable, 0.0), 2.0) if usable else 0.0


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.encode("utf-8"))


def synth_humanml3d(root: Path, amass_clips: list[dict[str, Any]], humanact12_names: list[str],
                    seed: int, amass_rows: int | None = None) -> dict[str, Any]:
    """Write ``root/humanml3d/`` (index.csv, texts/, split files) for the given AMASS clips (dicts
    with ``rel`` like ``CMU/01/01_01_poses.npz``, raw ``fps``, raw ``frames``, ``dataset``,
    ``action``, optional ``layout``) and HumanAct12 raw file names. SMPL-X G clips (``layout``
    "smplx" or ``*_stageii.npz``: HumanML3D uses SMPL+H G only) and clips too short for a 2-frame
    crop after the lead-in trim get no row (listed under ``skipped``). Each other clip gets 1-3
    crops (2 for the first); with ``amass_rows``, 1 or more crops each so that the AMASS rows come
    to about ``amass_rows`` (at least one per usable clip, at most three). Same inputs and seed,
    same bytes."""
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    skipped: list[str] = []
    clips = sorted(amass_clips, key=lambda c: str(c["rel"]))
    extra = None if amass_rows is None else _extra_crops(clips, amass_rows)
    for clip in clips:
        clip_rows = _amass_rows(clip, first=not rows, rng=rng, extra=extra)
        if not clip_rows:
            skipped.append(str(clip["rel"]))
        rows += clip_rows
    for name in sorted(humanact12_names):
        meta = parse_name(name)
        rows.append({"source_path": f"./{hm.POSE_DATA}/humanact12/humanact12/{name}", "start": 0, "end": -1,
                     "action": COARSE_NAMES[meta["coarse_code"]], "frames": None})
    rows = [rows[i] for i in rng.permutation(len(rows))]
    width = max(6, len(str(max(len(rows) - 1, 0))))
    base = Path(root) / "humanml3d"

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(hm.INDEX_HEADER)
    ids = [f"{i:0{width}d}" for i in range(len(rows))]
    for clip_id, row in zip(ids, rows):
        writer.writerow([row["source_path"], row["start"], row["end"], f"{clip_id}.npy"])
    index_bytes = buf.getvalue().encode("utf-8")
    bad = [r.error for r in hm.parse_index_csv(index_bytes, "index.csv") if r.error]
    if bad:
        raise ValueError(f"synth_humanml3d would write unusable index rows: {bad[:3]}")
    base.mkdir(parents=True, exist_ok=True)
    (base / "index.csv").write_bytes(index_bytes)
    for clip_id, row in zip(ids, rows):
        text, mirrored = _text_file(row["action"], row["frames"], rng)
        _write(base / "texts" / f"{clip_id}.txt", text)
        _write(base / "texts" / f"{hm.mirror_id(clip_id)}.txt", mirrored)

    order = [ids[i] for i in rng.permutation(len(ids))]
    n_val = round(_SPLIT_SHARE["val"] * len(ids)) or (1 if len(ids) >= 3 else 0)
    n_test = round(_SPLIT_SHARE["test"] * len(ids)) or (1 if len(ids) >= 3 else 0)
    base_splits = {"val": order[:n_val], "test": order[n_val:n_val + n_test], "train": order[n_val + n_test:]}
    splits = dict(base_splits, train_val=base_splits["train"] + base_splits["val"], all=order)
    counts = {}
    for split, members in splits.items():
        listed = sorted(members + [hm.mirror_id(m) for m in members])
        _write(base / f"{split}.txt", "".join(f"{m}\n" for m in listed))
        counts[split] = len(listed)
    return {"folder": str(base), "index": str(base / "index.csv"), "rows": len(rows),
            "amass_rows": sum(r["frames"] is not None for r in rows),
            "humanact12_rows": sum(r["frames"] is None for r in rows), "texts": 2 * len(rows),
            "splits": counts, "skipped": skipped}
