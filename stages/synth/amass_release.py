"""Release-shaped synthetic AMASS + BABEL + HumanML3D (``motionpipe synth --scale F`` for the
``amass``, ``babel`` and ``humanml3d`` sources), in the folder layout of ``synth --clips``:
``root/amass``, ``root/babel/babel_v1.0_release`` + ``root/babel/*.json``, ``root/humanml3d``.

* **AMASS files**: a fixed plan of the 12,660 SMPL+H G ``*_poses.npz`` files BABEL's
  ``featp_2_fps.json`` lists (sources.md §4.1 [V]), with its frame-rate mix exactly (120.0: 7560,
  100.0: 4367, 60.0: 638, 250.0: 57, 150.0: 9, 120.00004577636719: 17, 59.9999885559082: 12 [V]).
  ``--scale F`` writes a seeded random ``release_count(F, 12660)`` of them (``release_subset``), so
  each rate and folder keeps its share in expectation. Folders: the five counted in BABEL's
  feat_p (BioMotionLab_NTroje 1118, KIT 1438, CMU 764, BMLmovi 611, Eyes_Japan_Dataset 295 of
  4,720 [V]) in those proportions; the other twelve folders of the path-quirk list share the rest
  (EKUT takes what KIT leaves of the 100-fps files) [I]; which folder has which rate is ours
  apart from KIT/EKUT at 100 fps [I]. The folders HumanML3D trims (Eyes_Japan_Dataset, MPI_HDM05,
  TotalCapture, MPI_Limits, Transitions_mocap) are all there. Subject folders, names with AMASS's
  per-dataset flavour (spaces included: ACCAD, Eyes_Japan) and one ``shape.npz`` per subject
  written. Gender is a bytes 0-d array in the KIT, DFaust_67, SSM_synced, TotalCapture and
  Transitions_mocap files (unicode elsewhere) and SSM_synced's 59.9999885559082-fps files spell the
  rate ``mocap_frame_rate`` (as ``amass_writer.PLAN`` does on a few files) [I]. No SMPL-X G files.
* **Durations** [I]: log-normal, median 8.7 s, sigma 0.8, clipped to 1.5-60 s: mean about 11.8 s,
  BABEL's 34 h 44 m over 10,576 sequences [V]; the distribution itself is our choice.
* **Motion**: ``motion.long_window`` (a window of a few long 20-fps procedural clips per action,
  resampled to the file's rate, own start, speed and jitter: every file has distinct bytes),
  through ``amass_writer.amass_poses_from_motion`` (fingers curled), ``_dmpls``, the subject's
  betas and gender (``_subject``).
* **BABEL**: ``babel_writer.synth_babel`` over the written files (one sequence each).
* **HumanML3D**: ``humanml3d_writer.synth_humanml3d`` over the written files and the HumanAct12
  names given, asked for about ``F * 13,425`` AMASS rows (the real index: 14,616 rows, 1,191 of
  them HumanAct12 [V]): one crop per usable clip, a second on the fraction that makes up the
  rest (clips under about 2 s after the lead-in trim get none). Captions carry a start/end
  sub-range on 35% of the captions of crops of 100 frames or more, which comes to about 14% of
  the AMASS captions [I: the real share is not known to us]; 10% of all captions are ``nan#nan``.

Speed: 115-135 MB/s of output (AMASS + BABEL + HumanML3D) on one core after the one-off
per-process setup (the torch import and the long bank clips, about 3 s), measured with
``bench/bench_synth.py`` (scale 0.01, 127 files, 225 MB, the second of two runs in one process) on the
shared 2-core development VM; the first run, setup included, gave about 45 MB/s. At scale 1 the
plan makes about 16.6 M frames, 22 GB, 41.5 h of motion. Same scale and seed, same bytes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stages.synth import motion as mo
from stages.synth.amass_writer import _dmpls, _subject, amass_poses_from_motion, write_amass_npz, write_shape_npz
from stages.synth.release_scale import release_subset

RELEASE_FILES = 12_660  # featp_2_fps.json entries (sources.md §4.1 [V])
RELEASE_RATES = {120.0: 7560, 100.0: 4367, 60.0: 638, 250.0: 57, 150.0: 9, 120.00004577636719: 17,
                 59.9999885559082: 12}
HUMANML3D_ROWS, HUMANML3D_HUMANACT12_ROWS = 14_616, 1_191  # index.csv (humanml3d_t2mgpt.md §2.2 [V])
HUMANML3D_AMASS_ROWS = HUMANML3D_ROWS - HUMANML3D_HUMANACT12_ROWS
DURATION_MEDIAN, DURATION_SIGMA, DURATION_RANGE = 8.7, 0.8, (1.5, 60.0)  # seconds [I]

# AMASS folder -> files per rate (sums: RELEASE_RATES, 12,660). The first five in BABEL's feat_p
# proportions [V], the rest [I].
FOLDERS: dict[str, dict[float, int]] = {
    "BioMotionLab_NTroje": {120.0: 2999}, "KIT": {100.0: 3857}, "CMU": {120.0: 1631, 60.0: 418},
    "BMLmovi": {120.0: 1639}, "Eyes_Japan_Dataset": {250.0: 57, 120.0: 734}, "EKUT": {100.0: 510},
    "ACCAD": {120.0: 200}, "MPI_HDM05": {120.0: 180}, "Transitions_mocap": {120.0: 70}, "DFaust_67": {60.0: 110},
    "MPI_mosh": {150.0: 9, 120.0: 31}, "TCD_handMocap": {120.0: 30}, "TotalCapture": {60.0: 70},
    "MPI_Limits": {60.0: 40}, "SFU": {120.0: 25}, "HumanEva": {120.0: 20},
    "SSM_synced": {120.00004577636719: 17, 59.9999885559082: 12, 120.0: 1},
}
# Folder -> (subject pattern, files per subject, file stem pattern); fields: {s} the subject,
# {n} its number, {k} the take, {w}/{W}/{p} the action as a word / CamelCase / phrase. Our names,
# in the style of the real ones (sources.md §4.1 examples, amass_writer.PLAN).
NAMING: dict[str, tuple[str, int, str]] = {
    "BioMotionLab_NTroje": ("rub{n:03d}", 26, "{k:04d}_{w}1"), "KIT": ("{n}", 14, "{w}{k:02d}"),
    "CMU": ("{n:02d}", 15, "{n:02d}_{k:02d}"), "BMLmovi": ("Subject_{n}_F_MoSh", 20, "Subject_{n}_F_{k}"),
    "Eyes_Japan_Dataset": ("{eyes}", 66, "{w}-{k:02d}-side {w}-{s}"), "EKUT": ("{n}", 15, "{W}_{k:02d}"),
    "ACCAD": ("Subject{n}General_c3d", 20, "A{k} - {p}"), "MPI_HDM05": ("{hdm}", 45, "HDM_{s}_{a:02d}-{b:02d}_01_120"),
    "Transitions_mocap": ("mazen_c3d", 70, "{w}_{k:02d}"), "DFaust_67": ("500{n:02d}", 10, "500{n:02d}_{w}{k}"),
    "MPI_mosh": ("000{n:02d}", 8, "{w}_{k:02d}"), "TCD_handMocap": ("ExperimentDatabase", 30, "{W}_{k}"),
    "TotalCapture": ("s{n}", 14, "{w}{k}"), "MPI_Limits": ("03{n:03d}", 10, "op{k}"),
    "SFU": ("{n:04d}", 5, "{n:04d}_{W}{k:03d}"), "HumanEva": ("S{n}", 7, "{W}_{k}"),
    "SSM_synced": ("20160330_0{n:04d}", 6, "{w}_sync{k}"),
}
_EYES = ("aita", "frederic", "hamada", "ichige", "kaiwa", "kanno", "kawaguchi", "kudo", "shiono", "takiguchi",
         "yamaoka", "yokoyama")
_HDM = ("bk", "dg", "mm", "tr")
_WORDS = {"walk": ("walking", "Walking", "Walk"), "arm_raise": ("raise_arms", "RaiseArms", "Arms up"),
          "jump": ("jump", "Jump", "Jump"), "throw": ("throw", "Throw", "Throw ball"),
          "wave": ("waving", "Wave", "Wave"), "sit": ("sitting", "SitDown", "Stand to sit")}
_ACTION_SHARE = {"walk": 0.32, "arm_raise": 0.14, "jump": 0.12, "throw": 0.10, "wave": 0.12, "sit": 0.20}  # [I]
GENDER_BYTES = frozenset({"KIT", "DFaust_67", "SSM_synced", "TotalCapture", "Transitions_mocap"})  # [I]
FRAME_RATE_KEY = {("SSM_synced", 59.9999885559082): "mocap_frame_rate"}  # else the layout's own [I]


@dataclass(frozen=True)
class PlannedFile:
    """One of the release's 12,660 SMPL+H G files."""

    index: int
    dataset: str
    subject: str
    stem: str
    fps: float
    action: str

    @property
    def rel(self) -> str:
        return f"{self.dataset}/{self.subject}/{self.stem}_poses.npz"

    @property
    def gender_as_bytes(self) -> bool:
        return self.dataset in GENDER_BYTES

    @property
    def framerate_key(self) -> str | None:
        return FRAME_RATE_KEY.get((self.dataset, self.fps))


def _subject_name(dataset: str, n: int) -> str:
    pattern = NAMING[dataset][0]
    return pattern.format(n=n, eyes=_EYES[(n - 1) % len(_EYES)] + ("" if n <= len(_EYES) else str(n)),
                          hdm=_HDM[(n - 1) % len(_HDM)] + ("" if n <= len(_HDM) else str(n)))


@functools.lru_cache(maxsize=1)
def release_plan() -> tuple[PlannedFile, ...]:
    """The fixed 12,660 planned files (folder by folder, rates in blocks: a subject mostly has one
    rate), sorted by nothing but their index; unique ``rel``."""
    rng = np.random.default_rng(12_660)
    actions = list(_ACTION_SHARE)
    share = np.array(list(_ACTION_SHARE.values()))
    plan: list[PlannedFile] = []
    for dataset, rates in FOLDERS.items():
        _, per_subject, stem_pattern = NAMING[dataset]
        files = [fps for fps, count in rates.items() for _ in range(count)]
        picks = rng.choice(len(actions), size=len(files), p=share / share.sum())
        for j, (fps, pick) in enumerate(zip(files, picks)):
            n, k = 1 + j // per_subject, 1 + j % per_subject
            subject = _subject_name(dataset, n)
            action = actions[int(pick)]
            w, camel, phrase = _WORDS[action]
            stem = stem_pattern.format(s=subject, n=n, k=k, w=w, W=camel, p=phrase, a=1 + (k - 1) // 10,
                                       b=1 + (k - 1) % 10)
            plan.append(PlannedFile(len(plan), dataset, subject, stem, fps, action))
    return tuple(plan)


def _check_plan() -> None:
    plan = release_plan()
    rates: dict[float, int] = {}
    for f in plan:
        rates[f.fps] = rates.get(f.fps, 0) + 1
    if len(plan) != RELEASE_FILES or rates != RELEASE_RATES or len({f.rel for f in plan}) != RELEASE_FILES:
        raise AssertionError("amass_release: the plan lost the release's counts")


def chosen_files(scale: float, seed: int) -> list[PlannedFile]:
    """The planned files written at fraction ``scale`` (plan order)."""
    plan = release_plan()
    return [plan[int(i)] for i in release_subset(scale, RELEASE_FILES, np.random.default_rng([seed, 12_660]))]


def _duration(rng: np.random.Generator) -> float:
    return float(np.clip(rng.lognormal(math.log(DURATION_MEDIAN), DURATION_SIGMA), *DURATION_RANGE))


def write_planned_file(folder: Path, planned: PlannedFile, seed: int) -> dict[str, Any]:
    """Write one planned file under ``folder`` (the AMASS root); its content depends only on
    ``planned`` and ``seed``. Returns the clip dict BABEL and HumanML3D take (plus ``bytes``)."""
    rng = np.random.default_rng([seed, 15, planned.index])
    fps = planned.fps
    frames = int(math.ceil(_duration(rng) * fps))
    m = mo.long_window(planned.action, frames, fps, rng)
    poses, trans = amass_poses_from_motion(m.axis_angle[0], m.joints[0, :, 0].astype(np.float64), "smplh", fps, rng)
    betas, gender = _subject(seed, planned.dataset, planned.subject)
    path = folder / planned.rel
    write_amass_npz(path, poses, trans, betas, gender, fps, layout="smplh", gender_as_bytes=planned.gender_as_bytes,
                    dmpls=_dmpls(frames, fps, rng), framerate_key=planned.framerate_key)
    return {"rel": planned.rel, "fps": fps, "frames": frames, "dataset": planned.dataset,
            "subject": planned.subject, "action": planned.action, "layout": "smplh", "bytes": path.stat().st_size}


def _derived_seed(seed: int, source: int) -> int:
    return int(np.random.default_rng([seed, source]).integers(2**31))


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def synth_amass_release(root: Path, scale: float, seed: int = 0,
                        humanact12_names: list[str] | None = None) -> dict[str, Any]:
    """``root/amass`` (the chosen motion files and a ``shape.npz`` per subject), ``root/babel``
    (release JSONs, label index, featp_2_fps.json) and ``root/humanml3d`` (index.csv, texts,
    splits; rows for ``humanact12_names`` too, raw HumanAct12 file names). Returns counts and
    ``bytes`` (everything written under the three folders)."""
    from stages.synth.babel_writer import synth_babel
    from stages.synth.humanml3d_writer import synth_humanml3d

    root = Path(root)
    _check_plan()
    chosen = chosen_files(scale, seed)
    folder = root / "amass"
    clips = [write_planned_file(folder, planned, seed) for planned in chosen]
    subjects: dict[tuple[str, str], bool] = {}
    for planned in chosen:
        subjects[(planned.dataset, planned.subject)] = planned.gender_as_bytes
    amass_bytes = sum(c.pop("bytes") for c in clips)
    for (dataset, subject), as_bytes in sorted(subjects.items()):
        betas, gender = _subject(seed, dataset, subject)
        path = folder / dataset / subject / "shape.npz"
        write_shape_npz(path, betas, gender, gender_as_bytes=as_bytes)
        amass_bytes += path.stat().st_size
    babel = synth_babel(root, clips, _derived_seed(seed, 1))
    hml = synth_humanml3d(root, clips, sorted(humanact12_names or []), _derived_seed(seed, 2),
                          amass_rows=round(scale * HUMANML3D_AMASS_ROWS))
    babel_bytes, hml_bytes = _folder_bytes(root / "babel"), _folder_bytes(root / "humanml3d")
    seconds = sum(c["frames"] / c["fps"] for c in clips)
    return {"folder": str(folder), "files": len(clips), "shape_files": len(subjects),
            "hours": round(seconds / 3600, 2), "babel_sequences": babel["sequences"], "hml_rows": hml["rows"],
            "hml_amass_rows": hml["amass_rows"], "hml_humanact12_rows": hml["humanact12_rows"],
            "texts": hml["texts"], "amass_bytes": amass_bytes, "bytes": amass_bytes + babel_bytes + hml_bytes}
