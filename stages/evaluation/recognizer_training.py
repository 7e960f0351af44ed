"""Training the action-recognition evaluator (``stages/evaluation/recognition.py``) on a view's clips.

:func:`train_recognizer` trains on (T, F) inputs: seeded numpy batches (a shuffled pass over the
clips per epoch), a random ``window`` per clip and step, Adam, cross-entropy, initial hidden states
from a seeded ``torch.Generator`` unless ``hidden_init = "zeros"``. :func:`train_recognizer_record`
trains on an ``actor_*`` or ``dsag*`` view's shards (the split's samples in clip-id order, joints
through ``recognizer_input``) and returns the model as a CHECKPOINT record; the global DAG stage is
``stages/steps/recognizers.py``.
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np



@dataclass(frozen=True)
class RecognizerParams:
    max_steps: int = 300
    batch_size: int = 32
    lr: float = 1e-3  # Adam
    seed: int = 0
    hidden_init: Literal["zeros", "seeded", "random"] = "zeros"
    window: int | None = 60  # frames per training crop (ACTOR evaluates 60-frame motions); None or 0: whole clips
    split: str = "train"  # ACTOR / Action2Motion fit and evaluate on the training set (Mathux/ACTOR#11)
    max_frames: int | None = None  # clips are cut to their first max_frames frames (None or 0: no limit)
    num_classes: int | None = None  # None or 0: the label space's size (HumanAct12 12 / 34, UESTC 40, dsag views'
    # declared count), else the largest class index + 1 (BABEL)


def _crop(clip: np.ndarray, window: int | None, start: int | None) -> np.ndarray:
    if not window or clip.shape[0] <= window:
        return clip
    s = (clip.shape[0] - window) // 2 if start is None else start
    return clip[s:s + window]


def eval_crops(clips: list[np.ndarray], window: int | None) -> list[np.ndarray]:
    """The deterministic evaluation inputs of training clips: the centre ``window`` frames."""
    return [_crop(c, window, None) for c in clips]


def train_recognizer(clips: list[np.ndarray], labels: Any, num_classes: int, params: RecognizerParams):
    """Train a :class:`MotionRecognizer` on (T, F) float32 ``clips`` with class indices ``labels``.

    Deterministic for a seed (model init under a forked global RNG, numpy batches and windows,
    a torch Generator for the initial states). Returns ``(model in eval mode, report)``; the report
    has ``steps``, ``final_loss`` (mean of the last epoch's worth of steps, at most 10),
    ``train_accuracy`` (on :func:`eval_crops`), ``clips`` and ``frames``."""
    import torch

    from stages.evaluation.recognition import MotionRecognizer, extract_features, pad_batch

    labels = np.asarray(labels, np.int64)
    if not clips or len(clips) != len(labels):
        raise ValueError(f"train_recognizer: {len(clips)} clips and {len(labels)} labels (need the same, > 0)")
    if labels.min() < 0 or labels.max() >= num_classes:
        raise ValueError(f"train_recognizer: labels {labels.min()}..{labels.max()} do not fit {num_classes} classes")
    shapes = {tuple(np.shape(c)) for c in clips}
    width = {s[1] for s in shapes if len(s) == 2 and s[0] > 0}
    if len(width) != 1 or any(len(s) != 2 or s[0] == 0 for s in shapes):
        raise ValueError(f"train_recognizer: clips must be (T > 0, F) with one F, got shapes {sorted(shapes)[:5]}")
    if (params.window or 0) < 0 or (params.max_frames or 0) < 0 or params.max_steps < 0 or params.batch_size < 1:
        raise ValueError(f"train_recognizer: window, max_frames, max_steps must be >= 0 and batch_size >= 1 ({params})")
    window = params.window or None  # TOML has no null: 0 means whole clips
    if params.max_frames:
        clips = [c[:params.max_frames] for c in clips]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(params.seed)
        model = MotionRecognizer(width.pop(), num_classes, hidden_init=params.hidden_init)
    if params.hidden_init == "random":  # deterministic training: seeded draws (restored at the end)
        model.hidden_init, model.config["hidden_init"] = "seeded", "seeded"
    gen = torch.Generator().manual_seed(params.seed)
    rng = np.random.default_rng(params.seed)
    opt = torch.optim.Adam(model.parameters(), lr=params.lr)
    n, B = len(clips), min(params.batch_size, len(clips))
    order, pos, losses = rng.permutation(n), 0, []
    model.train()
    for _ in range(params.max_steps):
        if pos + B > n:  # a new shuffled pass (drop the tail)
            order, pos = rng.permutation(n), 0
        idx = order[pos:pos + B]
        pos += B
        batch = []
        for i in idx:
            c = clips[i]
            room = c.shape[0] - (window or c.shape[0])
            batch.append(_crop(c, window, int(rng.integers(0, room + 1)) if room > 0 else 0))
        x, lengths = pad_batch(batch)
        _, logits = model(x, lengths, generator=gen)
        loss = torch.nn.functional.cross_entropy(logits, torch.from_numpy(labels[idx]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    model.eval()
    _, logits = extract_features(model, eval_crops(clips, window), seed=params.seed)
    model.hidden_init, model.config["hidden_init"] = params.hidden_init, params.hidden_init
    accuracy = float(np.mean(logits.argmax(axis=1) == labels))
    tail = losses[-min(10, max(1, n // B)):] if losses else []
    report = {"steps": params.max_steps, "final_loss": float(np.mean(tail)) if tail else None,
              "train_accuracy": accuracy, "clips": n, "frames": int(sum(c.shape[0] for c in clips))}
    return model, report


# -- the DAG stage -------------------------------------------------------------------------------

def _class_index(meta: dict) -> int:
    from stages.training.dsag import class_index  # ``ntu1`` / ``coarse1`` labels are 1-based

    space = meta.get("label_space")
    return class_index(meta["y"], space) if isinstance(space, dict) else int(meta["y"])


def _space_size(space: Any) -> int | None:
    """The number of classes of a label space, where the space fixes it (else None)."""
    if isinstance(space, dict):
        return space.get("num_classes")
    from stages.readers import humanact12, uestc

    return {humanact12.COARSE_SPACE: len(humanact12.COARSE_NAMES), humanact12.FINE_SPACE: len(humanact12.FINE_NAMES),
            uestc.LABEL_SPACE: uestc.NUM_ACTIONS}.get(space)


def _class_name(meta: dict) -> str | None:
    """The sample's class name, from its ``labels`` (or the NTU class list for the NTU DSAG layout)."""
    space = meta.get("label_space")
    if isinstance(space, dict):
        if "action" in meta and meta.get("source") == "ntu":
            from stages.readers.ntu_naming import class_name

            return class_name(int(meta["action"]))
        from stages.xpose.selection import clip_label_space

        space = clip_label_space(space)  # HumanAct12-Xpose: the clip label its y counts in
    return next((str(lab["name"]) for lab in meta.get("labels") or [] if lab.get("space") == space), None)


def sample_joints(sample: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """World joints of a view sample and the persons' validity: ``actor_*``: ``joints3d`` (they
    include the translation); ``dsag*``: ``x`` plus each person's root from ``root_residual``
    (person 1: root[:3]; person 2: root[:3] + root[3:], as DSAG's sampler), with ``mask``.
    Cut to the sample's JSON ``length``."""
    T = int(sample["json"].get("length", 0)) or None
    if "joints3d" in sample:
        return np.asarray(sample["joints3d"])[:T], None
    if "x" in sample and "root_residual" in sample:
        r = np.asarray(sample["root_residual"], np.float64)
        roots = np.stack([r[:, :3], r[:, :3] + r[:, 3:6]], axis=1)  # (T, 2, 3)
        joints = np.asarray(sample["x"], np.float64) + roots[:, :, None, :]
        return joints[:T], np.asarray(sample["mask"], bool)[:T]
    raise ValueError(f"clip {sample['__key__']}: a recognizer needs 'joints3d' (actor views) or 'x' + "
                     f"'root_residual' (dsag views), the sample has {sorted(k for k in sample if k != 'json')}")


def read_view(shards: Any, shard_set: dict, split: str) -> tuple[list[str], list[np.ndarray], list[dict]]:
    """(clip ids, recognizer inputs, sample JSONs) of one split of a view's shard outputs, sorted."""
    from stages.evaluation.recognition import recognizer_input
    from stages.shards.format import ShardSet
    from stages.training.records import materialise

    rows = []
    with tempfile.TemporaryDirectory(prefix="recognizer_") as tmp:
        folder = materialise(shards, shard_set["*"], Path(tmp) / "shards")
        with ShardSet(folder, split) as ss:
            for i in range(len(ss)):
                s = ss.sample(i)
                joints, valid = sample_joints(s)
                rows.append((s["__key__"], recognizer_input(joints, valid), s["json"]))
    rows.sort(key=lambda r: r[0])
    return [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]


def train_recognizer_record(shards: Any, shard_set: dict, params: RecognizerParams) -> dict:
    """The recognizer of one view trained on ``params.split`` (shard outputs as a global stage gets
    them), as a CHECKPOINT record (``stages/steps/recognizers.py`` is the stage)."""
    import torch

    from stages.evaluation.recognition import recognizer_to_record

    manifest = shard_set["*"]["manifest"]
    view = manifest["dataset"]["view"]
    if params.split != "train" and not manifest.get("samples", {}).get(params.split):
        raise ValueError(f"recognizer on view {view!r}: no {params.split!r} samples "
                         f"(splits: {dict(sorted(manifest.get('samples', {}).items()))})")
    keys, clips, metas = read_view(shards, shard_set, params.split)
    labels = [_class_index(m) for m in metas]
    space = metas[0].get("label_space")
    num_classes = int(params.num_classes or _space_size(space) or max(labels) + 1)
    names: dict[str, str] = {}
    for label, m in zip(labels, metas):
        name = _class_name(m)
        if name is not None:
            names.setdefault(str(label), name)
    model, report = train_recognizer(clips, labels, num_classes, params)
    meta = {"view": view, "split": params.split, "label_space": space, "params": asdict(params),
            "class_names": dict(sorted(names.items(), key=lambda kv: int(kv[0]))),
            "class_counts": {str(c): int(n) for c, n in zip(*np.unique(labels, return_counts=True))},
            "clip_ids_sha256": _ids_digest(keys), **report,
            "input": "recognizer_input: joints with translation, persons flattened, root of frame 0 at the origin",
            "torch": torch.__version__}
    return recognizer_to_record(model, meta)


def _ids_digest(keys: list[str]) -> str:
    import hashlib

    return hashlib.sha256("\n".join(keys).encode()).hexdigest()
