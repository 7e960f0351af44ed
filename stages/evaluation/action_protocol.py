"""The action-conditioned evaluation protocol (Action2Motion / ACTOR style) for UM-CVAE and DSAG.

For each repetition ``r`` of ``seeds`` (ACTOR: 20, seeds 0..19; models_dsag_umcvae.md §6.1):

1. the real set: the ``split`` clips of a shard view (ACTOR: GT = the training set), at most
   ``num_seq_max`` of them (a uniform subset drawn with seed ``r`` when there are more), in clip-id
   order;
2. the generated set: per class of the real set, as many motions as its real clips (ACTOR generates
   for the labels of the GT batches) or ``per_class`` each, from the existing samplers
   (``sample_umcvae`` / ``sample_dsag``); class ``c`` is drawn with seed
   ``SeedSequence([r, c]).generate_state(1)[0]`` (so classes do not share z draws);
3. features and logits of both sets from the recognizer (``extract_features(seed=r)``: the seed of
   a ``"seeded"`` hidden state; for ``"random"`` torch's global RNG is seeded with it, as ACTOR's
   ``fixseed``);
4. accuracy, FID (real vs generated), diversity (``diversity_pairs`` pairs) and multimodality
   (``multimodality_pairs`` same-class pairs per class) with ``np.random.default_rng(r)`` (a fresh one
   for the generated and for the real set), the same on the real set (``gt``; its FID is against a
   second real pass with hidden-state seed ``r + seeds``, ACTOR's ``gt2``: 0 with ``"zeros"``), and
   MMD-A / MMD-S on the raw joints for each variant (class pairing, counts, frames and
   normalisation passed to :func:`stages.evaluation.mmd.class_conditional_mmd`, rng seeded ``r``).

Each metric is summarised over the repetitions (:func:`stages.evaluation.intervals.summarise`: mean,
ACTOR's 1.96 x variance interval, the true 95 % interval). Real clips are read as the recognizer's
training reads them (``sample_joints``: actor views' ``joints3d``, DSAG views' ``x`` plus the roots,
0-based class indices) and, by default, centre-cropped to the model's frame count (ACTOR compares
motions of the generated length). Generated joints: UM-CVAE's FK joints plus translation (the first
J_real joints when the view keeps fewer: BABEL's 22), DSAG's ``joints`` cut to the length from its
length code, the second person masked out for the classes whose real clips mostly have one. For the
MMDs both sets get the root of frame 0 at the origin (as the recognizer's input) and are padded by
repeating the last frame to a common length before ``class_conditional_mmd`` frames them.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np


PAPER_SEEDS, QUICK_SEEDS = 20, 3
SEEDS_RULE = "seeds = None: 20 (ACTOR) for a paper-preset model, 3 otherwise (tiny models, demos)"
GENERATION_SEED_RULE = "class c of repetition r: numpy SeedSequence([r, c]).generate_state(1)[0]"
MMD_VARIANTS = ("sa_gcn", "dsag_mugl")


class EvaluationError(ValueError):
    """The protocol cannot run on these inputs; the message names the input and why."""


class TooFewClips(EvaluationError):
    """The real split holds fewer than two clips: no covariance, so no FID (a stage skips)."""


@dataclass(frozen=True)
class ProtocolParams:
    """Settings of the action-conditioned protocol (all recorded in the metrics JSON)."""
    seeds: int | None = None  # repetitions, seeds 0..seeds-1; None: 20 (ACTOR) for a paper-preset model, else 3
    per_class: int | None = None  # generated motions per class; None = the real set's class counts (ACTOR)
    num_seq_max: int = 3000  # ACTOR's cap on the real set
    diversity_pairs: int = 200
    multimodality_pairs: int = 20  # same-class pairs per class
    mmd_variants: tuple[str, ...] = MMD_VARIANTS
    mmd_modes: tuple[str, ...] = ("a", "s")
    mmd_per_class: int | None = None  # motions per class in the MMDs (None: all, equal counts per class)
    frames: int | None = None  # MMD frame count (None: mmd's default handling)
    normalise: str = "none"  # MMD coordinate normalisation (see stages/evaluation/mmd.py)
    split: str = "train"  # GT = the training set (ACTOR)
    second_person: Literal["from_real", "always", "never"] = "from_real"  # DSAG: the generated 2nd person
    real_crop: Literal["model_frames", "none"] = "model_frames"  # real clips: centre crop to the model's T
    mmd_frame_mode: Literal["crop", "resample"] = "crop"  # with ``frames``: crop or resample to it
    batch_size: int = 64  # recognizer batches


@dataclass
class MotionSet:
    """Clips (each (T, J, 3) or (T, P, J, 3) joints), their labels, lengths and person masks."""
    joints: list[np.ndarray]
    labels: np.ndarray
    lengths: np.ndarray
    valid: list[np.ndarray | None]
    keys: list[str]


# -- the real set -----------------------------------------------------------------------------------

def read_real(folder: Path, split: str) -> tuple[str, MotionSet, dict[int, str]]:
    """The view name, the ``split`` clips of a shard folder (clip-id order) and the class names.
    Joints, labels and names as the recognizer's training reads them (``sample_joints``, the 0-based
    class index); lengths: the clip's frames, or for DSAG views the length decoded from its length
    code (the rule applied to the generated clips)."""
    from stages.evaluation.recognizer_training import _class_index, _class_name, sample_joints
    from stages.models.dsag import length_from_code
    from stages.shards.format import ShardError, ShardSet

    try:
        shards = ShardSet(folder, split)
    except ShardError as exc:
        raise EvaluationError(f"{folder}: {exc}") from None
    view = str(shards.manifest["dataset"].get("view", ""))
    if not (view.startswith("actor") or view.startswith("dsag")):
        raise EvaluationError(f"{folder}: view {view!r}; the action protocol evaluates actor_* and dsag* views")
    rows = []
    names: dict[int, str] = {}
    with shards:
        for i in range(len(shards)):
            s = shards.sample(i)
            y = _class_index(s["json"])
            names.setdefault(y, _class_name(s["json"]) or str(y))
            joints, valid = sample_joints(s)
            n = int(length_from_code(s["length_code"])) if "length_code" in s else int(joints.shape[0])
            rows.append((str(s["__key__"]), np.asarray(joints, np.float64), y, n, valid))
    rows.sort(key=lambda r: r[0])
    if not rows:
        raise EvaluationError(f"{folder}: the {split!r} split has no clips")
    return view, MotionSet([r[1] for r in rows], np.array([r[2] for r in rows], np.int64),
                           np.array([r[3] for r in rows], np.int64), [r[4] for r in rows],
                           [r[0] for r in rows]), dict(sorted(names.items()))


def centre_crop(s: MotionSet, frames: int) -> MotionSet:
    """Clips longer than ``frames`` cut to their centre ``frames`` (shorter ones kept whole)."""
    def cut(a):
        if a is None or a.shape[0] <= frames:
            return a
        start = (a.shape[0] - frames) // 2
        return a[start:start + frames]

    return MotionSet([cut(j) for j in s.joints], s.labels, s.lengths, [cut(v) for v in s.valid], s.keys)


def subset(real: MotionSet, limit: int, seed: int) -> MotionSet:
    """At most ``limit`` clips: a uniform subset (seeded) kept in clip-id order."""
    n = len(real.keys)
    if n <= limit:
        return real
    keep = np.sort(np.random.default_rng(seed).choice(n, limit, replace=False))
    return MotionSet([real.joints[i] for i in keep], real.labels[keep], real.lengths[keep],
                     [real.valid[i] for i in keep], [real.keys[i] for i in keep])


# -- the generated set ------------------------------------------------------------------------------

def class_seed(rep: int, cls: int) -> int:
    """The generation seed of class ``cls`` in repetition ``rep`` (:data:`GENERATION_SEED_RULE`)."""
    return int(np.random.SeedSequence([int(rep), int(cls)]).generate_state(1)[0])


def model_classes(checkpoint: Path) -> tuple[str, set[int], int, str | None]:
    """The checkpoint's kind, the classes it can generate (UM-CVAE: those in its FiLM bank), its
    frame count and preset."""
    from stages.training.checkpoint import load_checkpoint

    try:
        ckpt = load_checkpoint(checkpoint)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    kind = ckpt["kind"]
    if kind == "umcvae":
        bank = ckpt.get("bank")
        if not bank:
            raise EvaluationError(f"{checkpoint}: the UM-CVAE checkpoint has no FiLM bank")
        return (kind, {int(v) for v in bank["labels"].tolist()}, int(ckpt["config"].get("num_frames", 64)),
                ckpt.get("preset"))
    if kind == "dsag":
        return (kind, set(range(int(ckpt["config"]["num_classes"]))), int(ckpt["config"].get("frames", 64)),
                ckpt.get("preset"))
    raise EvaluationError(f"{checkpoint}: a {kind} checkpoint; the action protocol evaluates umcvae and dsag")


def two_person_classes(real: MotionSet) -> set[int]:
    """Classes whose real clips mostly have a second person (DSAG's masks)."""
    out = set()
    for c in np.unique(real.labels).tolist():
        idx = np.flatnonzero(real.labels == c)
        two = [bool(v is not None and v.shape[1] > 1 and v[:, 1].any()) for v in (real.valid[i] for i in idx)]
        if sum(two) * 2 > len(two):
            out.add(int(c))
    return out


def generate(kind: str, checkpoint: Path, counts: dict[int, int], rep: int, *, joints_kept: int,
             two_person: set[int]) -> MotionSet:
    """``counts[c]`` motions of each class ``c`` (sorted) from the existing samplers."""
    joints, labels, lengths, valid = [], [], [], []
    for c in sorted(counts):
        n = int(counts[c])
        if n <= 0:
            continue
        if kind == "umcvae":
            from stages.training.umcvae import sample_umcvae

            _, out = sample_umcvae(checkpoint, c, seed=class_seed(rep, c), num=n, with_joints=True)
            for clip in np.asarray(out, np.float64):
                joints.append(clip[:, :joints_kept])
                lengths.append(clip.shape[0])
                valid.append(None)
        else:
            from stages.training.dsag import sample_dsag

            out = sample_dsag(checkpoint, c, persons=2, seed=class_seed(rep, c), num=n)
            for clip, m in zip(np.asarray(out["joints"], np.float64), np.asarray(out["length"]).reshape(-1)):
                m = int(m)
                mask = np.ones((m, clip.shape[1]), bool)
                mask[:, 1:] = c in two_person
                joints.append(clip[:m])
                lengths.append(m)
                valid.append(mask)
        labels += [c] * n
    return MotionSet(joints, np.array(labels, np.int64), np.array(lengths, np.int64), valid,
                     [f"gen/{i:06d}" for i in range(len(labels))])


# -- metrics ----------------------------------------------------------------------------------------

def _aligned(s: MotionSet) -> list[np.ndarray]:
    """Joints with the root of person 0 at frame 0 at the origin, absent persons zeroed."""
    out = []
    for j, v in zip(s.joints, s.valid):
        a = j - (j[0, 0, 0] if j.ndim == 4 else j[0, 0])
        if v is not None:
            a = np.where(v[..., None, None], a, 0.0)
        out.append(a)
    return out


def _fixed_length(clips: list[np.ndarray], frames: int) -> np.ndarray:
    """(N, frames, ...) by cropping from frame 0 or repeating the last frame (ACTOR ``fair = False``)."""
    return np.stack([c[np.minimum(np.arange(frames), c.shape[0] - 1)] for c in clips])


def _features(model: Any, s: MotionSet, batch_size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    from stages.evaluation.recognition import extract_features, recognizer_input

    inputs = [recognizer_input(j, v) for j, v in zip(s.joints, s.valid)]
    size = model.config["input_size"]
    if inputs and inputs[0].shape[1] != size:
        raise EvaluationError(f"the recognizer takes {size} values per frame, the clips give {inputs[0].shape[1]} "
                              "(was it trained on another view?)")
    if model.config["hidden_init"] != "random":
        return extract_features(model, inputs, batch_size=batch_size, seed=seed)
    import torch

    # "random" draws from torch's global RNG; seed it per pass as ACTOR's fixseed(seed) does per
    # repetition, so the protocol stays reproducible (the caller's global RNG state is restored)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return extract_features(model, inputs, batch_size=batch_size, seed=seed)


def _set_metrics(feats: np.ndarray, logits: np.ndarray, labels: np.ndarray, num_classes: int, rep: int,
                 params: ProtocolParams) -> dict[str, Any]:
    from stages.evaluation import metrics

    acc, confusion = metrics.accuracy(logits, labels, num_classes)
    rng = np.random.default_rng(rep)
    return {"accuracy": acc, "confusion": confusion,
            "diversity": metrics.diversity(feats, params.diversity_pairs, rng),
            "multimodality": metrics.multimodality(feats, labels, params.multimodality_pairs, rng)}


def _mmds(real: MotionSet, gen: MotionSet, rep: int, params: ProtocolParams) -> dict[str, dict[str, Any]]:
    from stages.evaluation import mmd

    variants = mmd.VARIANTS  # sa_gcn, dsag_mugl
    frames = int(max(max(j.shape[0] for j in real.joints), max(j.shape[0] for j in gen.joints)))
    r, g = _fixed_length(_aligned(real), frames), _fixed_length(_aligned(gen), frames)
    # the unbiased estimator needs 2 clips per set: classes with fewer are left out (and recorded)
    rc, gc = Counter(real.labels.tolist()), Counter(gen.labels.tolist())
    small = sorted(c for c in set(rc) | set(gc) if min(rc.get(c, 0), gc.get(c, 0)) < 2)
    rk, gk = ~np.isin(real.labels, small), ~np.isin(gen.labels, small)
    if not rk.any() or not gk.any():
        return {name: {mode: {"mean": None, "excluded_classes": small} for mode in params.mmd_modes}
                for name in params.mmd_variants}
    out: dict[str, dict[str, Any]] = {}
    for name in params.mmd_variants:
        for mode in params.mmd_modes:
            res = mmd.class_conditional_mmd(r[rk], real.labels[rk], g[gk], gen.labels[gk], variants[name], mode=mode,
                                            per_class=params.mmd_per_class, frames=params.frames,
                                            normalise=params.normalise, rng=rep,  # = default_rng(rep), recorded
                                            frame_mode=params.mmd_frame_mode)
            out.setdefault(name, {})[mode] = {**res, "excluded_classes": small}
    return out


def _mmd_value(res: dict) -> float | None:
    return None if res.get("mean") is None else float(res["mean"])


def run_protocol(checkpoint: Path, recognizer_record: dict, shard_folder: Path, params: ProtocolParams,
                 progress: Any = None) -> dict[str, Any]:
    """The protocol on one model checkpoint file, one recognizer record and one shard folder: the
    ``dataset``, ``evaluator``, ``protocol``, ``metrics`` and ``length_analysis`` parts of the
    metrics JSON (the caller adds ``model``; :func:`stages.evaluation.lengths.length_plot_png` draws
    ``length_analysis``)."""
    from stages.evaluation import intervals
    from stages.evaluation.lengths import length_table
    from stages.evaluation.metrics import fid
    from stages.evaluation.recognition import record_to_recognizer, recognizer_digest

    from stages.evaluation import mmd

    for value, allowed, key in ((params.mmd_variants, tuple(mmd.VARIANTS), "mmd_variants"),
                                (params.mmd_modes, ("a", "s"), "mmd_modes"),
                                ((params.normalise,), mmd.NORMALISATIONS, "normalise")):
        unknown = [v for v in value if v not in allowed]
        if unknown:
            raise EvaluationError(f"{key}: unknown {unknown} (known: {', '.join(allowed)})")
    view, real_all, names = read_real(Path(shard_folder), params.split)
    kind, generable, model_frames, preset = model_classes(Path(checkpoint))
    seeds = params.seeds if params.seeds is not None else (PAPER_SEEDS if preset == "paper" else QUICK_SEEDS)
    if seeds < 1:
        raise EvaluationError(f"seeds must be >= 1, got {seeds}")
    if (kind == "umcvae") != view.startswith("actor"):
        raise EvaluationError(f"{shard_folder}: a {kind} model cannot be evaluated on the {view!r} view")
    try:
        model = record_to_recognizer(recognizer_record)
    except ValueError as exc:
        raise EvaluationError(f"evaluator: {exc}") from None
    num_classes = int(recognizer_record["meta"]["num_classes"])
    dropped = sorted(set(real_all.labels.tolist()) - generable)
    if dropped:  # e.g. classes absent from the UM-CVAE training split (no FiLM bank rows)
        keep = np.flatnonzero(~np.isin(real_all.labels, dropped))
        real_all = MotionSet([real_all.joints[i] for i in keep], real_all.labels[keep], real_all.lengths[keep],
                             [real_all.valid[i] for i in keep], [real_all.keys[i] for i in keep])
    if len(real_all.keys) < 2:
        raise TooFewClips(f"{shard_folder}: {len(real_all.keys)} real clip(s) of a class the model can generate "
                          f"in split {params.split!r}; the protocol needs at least 2 (FID fits a covariance)")
    if params.real_crop == "model_frames":  # ACTOR compares motions of the generated length
        real_all = centre_crop(real_all, model_frames)
    if int(real_all.labels.max()) >= num_classes:
        raise EvaluationError(f"evaluator: {num_classes} classes, the real set has class {int(real_all.labels.max())}")
    joints_kept = int(real_all.joints[0].shape[-2])
    two = two_person_classes(real_all) if params.second_person == "from_real" else (
        set(range(num_classes)) if params.second_person == "always" else set())
    per_rep: dict[str, list[float]] = {}
    mmd_rep: dict[str, dict[str, list[float]]] = {}
    mmd_settings: dict[str, Any] = {}
    first: dict[str, Any] = {}
    for rep in range(seeds):
        if progress:
            progress(rep)
        real = subset(real_all, params.num_seq_max, rep)
        counts = dict(Counter(real.labels.tolist())) if params.per_class is None else \
            {c: params.per_class for c in sorted(set(real.labels.tolist()))}
        gen = generate(kind, Path(checkpoint), counts, rep, joints_kept=joints_kept, two_person=two)
        rf, rl = _features(model, real, params.batch_size, rep)
        gf, gl = _features(model, gen, params.batch_size, rep)
        rf2, _ = _features(model, real, params.batch_size, rep + seeds)
        g = _set_metrics(gf, gl, gen.labels, num_classes, rep, params)
        t = _set_metrics(rf, rl, real.labels, num_classes, rep, params)
        values = {"accuracy": g["accuracy"], "fid": fid(rf, gf), "diversity": g["diversity"],
                  "multimodality": g["multimodality"], "gt.accuracy": t["accuracy"], "gt.fid": fid(rf, rf2),
                  "gt.diversity": t["diversity"], "gt.multimodality": t["multimodality"]}
        for key, v in values.items():
            per_rep.setdefault(key, []).append(float(v))
        for name, modes in _mmds(real, gen, rep, params).items():
            for mode, res in modes.items():
                mmd_rep.setdefault(name, {}).setdefault(mode, []).append(_mmd_value(res))
                if rep == 0:
                    mmd_settings.setdefault(name, {})[mode] = {k: v for k, v in res.items() if k not in ("mean",)}
        if rep == 0:
            first = {"real": real, "gen": gen, "counts": counts, "confusion": g["confusion"],
                     "gt_confusion": t["confusion"]}
    summary = {k: intervals.summarise(v, name=k) for k, v in per_rep.items()}
    metrics = {k: summary[k] for k in ("accuracy", "fid", "diversity", "multimodality")}
    metrics["gt"] = {k: summary[f"gt.{k}"] for k in ("accuracy", "fid", "diversity", "multimodality")}
    metrics["confusion_seed0"] = first["confusion"].tolist()
    metrics["gt"]["confusion_seed0"] = first["gt_confusion"].tolist()
    metrics["mmd"] = {name: {mode: intervals.summarise(v, name=f"mmd_{mode}.{name}") if None not in v else None
                             for mode, v in modes.items()}
                      for name, modes in mmd_rep.items()}
    real0, gen0 = first["real"], first["gen"]
    table = length_table(real0.lengths, real0.labels, gen0.lengths, gen0.labels, names)
    meta = recognizer_record["meta"]
    return {
        "dataset": {"view": view, "split": params.split, "clips": len(real_all.keys),
                    "counts": {str(c): int(n) for c, n in sorted(Counter(real_all.labels.tolist()).items())},
                    "classes_dropped": dropped, "class_names": {str(k): v for k, v in names.items()}},
        "evaluator": {"digest": recognizer_digest(recognizer_record), "hidden_init": meta.get("hidden_init"),
                      "num_classes": num_classes, "input_size": meta.get("input_size"), "view": meta.get("view"),
                      "hidden_seed": "repetition r (and r + seeds for the gt2 pass)"},
        "protocol": {**asdict(params), "seeds": seeds, "seeds_param": params.seeds, "seeds_rule": SEEDS_RULE,
                     "seed_values": list(range(seeds)),
                     "generation_seed": GENERATION_SEED_RULE, "generated_counts_seed0": {
                         str(c): int(n) for c, n in sorted(first["counts"].items())},
                     "real_clips_per_repetition": len(real0.keys),
                     "draw_seed": "np.random.default_rng(r), fresh for the generated and the real set",
                     "gt": "the real set; gt.fid against a second pass with hidden-state seed r + seeds",
                     "joints": ("actor: joints3d vs UM-CVAE FK joints (+ translation); dsag: x + roots vs "
                                "sample_dsag joints; root of frame 0 at the origin (recognizer_input; MMD inputs)"),
                     "model_frames": model_frames,
                     "two_person_classes": sorted(two) if kind == "dsag" else [],
                     "mmd_settings_seed0": mmd_settings, "length_analysis": "repetition 0's real and generated sets"},
        "metrics": metrics,
        "length_analysis": table,
    }


def evaluate_record(model_record: dict, recognizer_record: dict, shard_folder: Path,
                    params: ProtocolParams) -> dict[str, Any]:
    """:func:`run_protocol` on a training stage's checkpoint record (saved to a temporary file)."""
    from stages.training.records import checkpoint_from_record

    with tempfile.TemporaryDirectory(prefix="eval_") as tmp:
        path = checkpoint_from_record(model_record, Path(tmp) / "model.pt")
        return run_protocol(path, recognizer_record, shard_folder, params)
