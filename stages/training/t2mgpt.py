"""T2M-GPT training on shard sets: the VQ-VAE (:func:`train_vq`), tokenisation (:func:`tokenize`,
:func:`write_code_shards`) and the text-conditioned GPT (:func:`train_gpt`).

Recipe (humanml3d_t2mgpt.md §5.2, §5.5, §5.6): the VQ-VAE sees 64-frame windows of the train clips
with at least 64 frames, z-normalised with the feat_bias statistics (``t2m_mean``/``t2m_std``); the GPT
sees code sequences + End + Pad (to ``block_size``) with corrupted inputs (``pkeep``) and a caption
feature from a :mod:`~stages.training.text_encoders` encoder.

Both run on :mod:`stages.training.harness` (seeding, resume, DDP, checkpoints, metrics). Determinism:
the batch of step ``s`` is a pure function of (seed, s) (:class:`~stages.training.harness.StepBatches`),
window crops keyed by (seed, epoch, sample); torch's RNG (dropout, codebook noise) is re-seeded from
(seed, step) before every step.

Distributed: the VQ quantizer's codebook initialisation and EMA update see the whole global batch
(all-gathered, :func:`_sync_quantizer`), so W ranks compute what one process computes.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stages.training import distributed
from stages.training.checkpoint import load_checkpoint
from stages.training.harness import (LAST, Job, StepBatches, StepSampler, TrainResult, resolve_run, run,
                                    seed64)

# Training presets. "paper": the README runs (humanml3d_t2mgpt.md §5.5, §5.6). The VQ warm-up is
# counted in max_steps (1,000 + 300,000); milestones count the steps after the warm-up.
VQ_TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"batch_size": 256, "lr": 2e-4, "betas": (0.9, 0.99), "weight_decay": 0.0, "warmup": 1000,
              "milestones": (200_000,), "gamma": 0.05, "max_steps": 301_000, "window": 64,
              "recons": "l1_smooth", "aux_dims": "ric", "aux_weight": 0.5, "commit_weight": 0.02,
              "log_every": 200, "val_every": 1000, "save_every": 1000, "val_batch_size": 32},
    "tiny": {"batch_size": 16, "lr": 2e-3, "betas": (0.9, 0.99), "weight_decay": 0.0, "warmup": 10,
             "milestones": (1000,), "gamma": 0.05, "max_steps": 300, "window": 64,
             "recons": "l1_smooth", "aux_dims": "ric", "aux_weight": 0.5, "commit_weight": 0.02,
             "log_every": 10, "val_every": 100, "save_every": 100, "val_batch_size": 32},
}
GPT_TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"batch_size": 128, "lr": 1e-4, "betas": (0.5, 0.9), "weight_decay": 1e-6, "warmup": 0,
              "milestones": (150_000,), "gamma": 0.05, "max_steps": 300_000, "pkeep": 0.5, "edge_drop": True,
              "log_every": 200, "val_every": 5000, "save_every": 5000, "val_batch_size": 128},
    "tiny": {"batch_size": 16, "lr": 1e-3, "betas": (0.5, 0.9), "weight_decay": 1e-6, "warmup": 0,
             "milestones": (2000,), "gamma": 0.05, "max_steps": 300, "pkeep": 0.5, "edge_drop": True,
             "log_every": 10, "val_every": 100, "save_every": 100, "val_batch_size": 128},
}
CODES_VIEW = "t2m_codes"
__all__ = ["CODES_VIEW", "GPT_TRAIN_PRESETS", "VQ_TRAIN_PRESETS", "TrainResult", "tokenize", "tokenize_batch",
           "train_gpt", "train_vq", "write_code_shards"]


# -- distributed VQ ---------------------------------------------------------------------------------

def _gather_rows(t):
    """Concatenate ``t`` of every rank along dim 0, in rank order (equal shapes)."""
    import torch
    import torch.distributed as dist

    parts = [torch.empty_like(t) for _ in range(dist.get_world_size())]
    dist.all_gather(parts, t.contiguous())
    return torch.cat(parts)


def _sync_quantizer(quantizer) -> None:
    """Make an EMA quantizer's init/update see the global batch (every rank then holds the same
    codebook a single process would). Patches this instance's ``_first_vectors``/``_update``."""
    for name in ("_first_vectors", "_update"):
        if not callable(getattr(quantizer, name, None)):
            raise ValueError(f"distributed VQ training needs {type(quantizer).__name__}.{name}(x[, idx])")
    first, update = quantizer._first_vectors, quantizer._update
    inside = {"update": False}

    def first_vectors(x):
        return first(x if inside["update"] else _gather_rows(x))

    def synced_update(x, idx):
        inside["update"] = True
        try:
            return update(_gather_rows(x), _gather_rows(idx))
        finally:
            inside["update"] = False

    quantizer._first_vectors, quantizer._update = first_vectors, synced_update


# -- VQ-VAE -------------------------------------------------------------------------------------------

def _stat_names(prefix: str) -> tuple[str, str]:
    if prefix and not prefix.endswith("_"):
        prefix += "_"
    return f"{prefix}mean", f"{prefix}std"


class _Windows:
    """Map-style dataset over (epoch, index) items: the sample's ``motion`` window of that epoch."""

    def __init__(self, ds):
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, item: tuple[int, int]):
        epoch, i = item
        self.ds.set_epoch(epoch)
        return self.ds[i]["motion"]


def _stack(items: list):
    import torch

    return torch.stack(items)


def train_vq(shards: str | os.PathLike, out: str | os.PathLike, *, preset: str = "tiny",
             max_steps: int | None = None, batch_size: int | None = None, seed: int = 123, device: str = "cpu",
             resume: bool = False, stats_prefix: str = "t2m", log_every: int | None = None,
             val_split: str | None = "val", progress: bool = True, aux_dims: str | None = None,
             lr: float | None = None, warmup: int | None = None, val_every: int | None = None,
             save_every: int | None = None, num_workers: int = 0, tensorboard: bool = True,
             model_overrides: dict | None = None) -> TrainResult:
    """Train the T2M-GPT VQ-VAE on the ``motion`` tensor of an ``hml263`` shard set (train split).

    ``preset`` picks the model (``VQ_PRESETS``) and the recipe (``VQ_TRAIN_PRESETS``); the keyword
    arguments override the recipe (``None``: the preset's). ``aux_dims``: ``"ric"`` (dims 4:67, the
    reference's "velocity" loss) or ``"velocity"`` (193:259). Validation: reconstruction loss on the
    centre 64-frame window of each ``val_split`` clip (skipped when the split is absent); ``best.pt``
    keeps the lowest. Writes ``last.pt``, ``best.pt``, ``metrics.jsonl``, ``run.json`` into ``out``.
    """
    import torch

    from stages.models.t2mgpt_vq import VQ_PRESETS, VQVAE
    from stages.shards.format import ShardSet
    from stages.shards.torch_data import ShardMapDataset
    from stages.training.losses import vq_loss

    shards, out = Path(shards), Path(out)
    explicit = {"batch_size": batch_size, "max_steps": max_steps, "aux_dims": aux_dims, "lr": lr, "warmup": warmup,
                "log_every": log_every, "val_every": val_every, "save_every": save_every,
                "stats_prefix": stats_prefix, "model_overrides": dict(model_overrides) if model_overrides else None}
    train, ckpt = resolve_run(VQ_TRAIN_PRESETS, preset, explicit, out, resume, "t2mgpt-vq", seed)
    window = int(train["window"])
    prefix = train["stats_prefix"]
    mean_name, std_name = _stat_names(prefix)
    stats = ShardSet(shards, "train").stats
    for name in (mean_name, std_name):
        if name not in stats:
            raise ValueError(f"{shards / 'shards.json'}: needs stats {name!r} to normalise (stored: {sorted(stats)})")
    ds = ShardMapDataset(shards, "train", tensors=("motion",), window=window, crop="random", min_length=window,
                         normalize=prefix, seed=seed)
    if len(ds) == 0:
        raise ValueError(f"{shards}: no train clip has >= {window} frames")
    val_ds = None
    splits = ShardSet(shards).manifest["splits"]
    if val_split and val_split in splits:
        val_ds = ShardMapDataset(shards, val_split, tensors=("motion",), window=window, crop="center",
                                 min_length=window, normalize=prefix)
        if len(val_ds) == 0:
            val_ds = None
    cfg = VQ_PRESETS[preset]
    if train.get("model_overrides"):
        cfg = dataclasses.replace(cfg, **train["model_overrides"])
    losses = {k: train[k] for k in ("recons", "aux_dims", "aux_weight", "commit_weight")}
    d = distributed.setup(device)

    def build():
        return VQVAE(cfg), dataclasses.asdict(cfg)

    def batches(start: int, stop: int) -> Iterator:
        from torch.utils.data import DataLoader

        order = StepBatches(len(ds), int(train["batch_size"]), seed, d.rank, d.world)
        loader = DataLoader(_Windows(ds), batch_sampler=StepSampler(order, start, stop), collate_fn=_stack,
                            num_workers=num_workers, pin_memory=d.device.startswith("cuda"))
        return iter(loader)

    def step(net, batch, _step):
        x = batch.to(d.device, non_blocking=True)
        pred, commit, perplexity = net(x)
        loss, parts = vq_loss(pred, x, commit, **losses)
        return loss, {**parts, "perplexity": perplexity.detach()}

    def validate(model) -> dict:
        device = d.device
        n, sums = 0, {}
        vb = int(train["val_batch_size"])
        for first in range(0, len(val_ds), vb):
            x = torch.stack([val_ds[i]["motion"] for i in range(first, min(first + vb, len(val_ds)))]).to(device)
            pred, commit, _ = model(x)
            _, parts = vq_loss(pred, x, commit, **losses)
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + float(v) * x.shape[0]
            n += x.shape[0]
        return {k: v / n for k, v in sums.items()} | {"samples": n}

    extra = {"stats": {"mean": torch.from_numpy(np.asarray(stats[mean_name], np.float32)),
                       "std": torch.from_numpy(np.asarray(stats[std_name], np.float32)),
                       "names": [mean_name, std_name]}}
    return run(_t2mgpt_job(train, kind="t2mgpt-vq", out=out, preset=preset, seed=seed, dist=d, build=build,
                           batches=batches, step=step, validate=validate if val_ds is not None else None,
                           resume_from=ckpt, extra=extra, run_info={"text_encoder": None},
                           before_ddp=lambda model: _sync_quantizer(model.quantizer), progress=progress,
                           tensorboard=tensorboard))


def _t2mgpt_job(train: dict, **fields: Any) -> Job:
    """A :class:`~stages.training.harness.Job` with the recipe both T2M-GPT models share: AdamW,
    warm-up + multi-step LR, and the steps and intervals of ``train``."""
    import torch

    from stages.training.schedules import warmup_multistep

    def optimizer(model):
        params = [p for p in model.parameters() if p.requires_grad]
        return torch.optim.AdamW(params, lr=train["lr"], betas=tuple(train["betas"]),
                                 weight_decay=train["weight_decay"])

    def scheduler(opt):
        return warmup_multistep(opt, train["warmup"], train["milestones"], train["gamma"])

    log_every, val_every, save_every = (max(1, int(train[k])) for k in ("log_every", "val_every", "save_every"))
    return Job(train=train, max_steps=int(train["max_steps"]), optimizer=optimizer, scheduler=scheduler,
               log_every=log_every, val_every=val_every, save_every=save_every, **fields)


# -- tokenisation -------------------------------------------------------------------------------------

def tokenize(vq, motion_normalised: np.ndarray, *, unit_length: int = 4) -> np.ndarray:
    """(n,) int64 codes of one normalised clip (T, 263): cropped to ``(T // unit_length) *
    unit_length`` frames from frame 0 (deterministic; the reference crops once at a random offset)."""
    return tokenize_batch(vq, [motion_normalised], unit_length=unit_length)[0]


def tokenize_batch(vq, motions: list[np.ndarray], *, unit_length: int = 4, batch_size: int = 64
                   ) -> list[np.ndarray]:
    """:func:`tokenize` of many clips; clips of equal cropped length are encoded together."""
    import torch

    device = next(vq.parameters()).device
    crops = []
    for k, m in enumerate(motions):
        m = np.asarray(m, np.float32)
        if m.ndim != 2:
            raise ValueError(f"tokenize: clip {k}: expected (T, D) features, got {m.shape}")
        t = (m.shape[0] // unit_length) * unit_length
        if t == 0:
            raise ValueError(f"tokenize: clip {k} has {m.shape[0]} frames, fewer than one code ({unit_length})")
        crops.append(m[:t])
    out: list[np.ndarray | None] = [None] * len(crops)
    by_length: dict[int, list[int]] = {}
    for k, c in enumerate(crops):
        by_length.setdefault(c.shape[0], []).append(k)
    with torch.no_grad():
        for length in sorted(by_length):
            ids = by_length[length]
            for first in range(0, len(ids), batch_size):
                chunk = ids[first:first + batch_size]
                x = torch.from_numpy(np.stack([crops[k] for k in chunk])).to(device)
                codes = vq.encode(x).cpu().numpy().astype(np.int64)
                for k, c in zip(chunk, codes):
                    out[k] = c
    return out  # type: ignore[return-value]


def write_code_shards(vq_checkpoint: str | os.PathLike, shards: str | os.PathLike, out: str | os.PathLike, *,
                      device: str = "cpu", min_length: int = 1, max_length: int | None = None,
                      samples_per_shard: int = 4096, batch_size: int = 64) -> dict:
    """Tokenise every clip of an ``hml263`` shard set (every split; ``min_length <= T <= max_length``
    feature frames; the reference keeps 40 <= T < 200) into a ``t2m_codes`` shard set (tensor
    ``codes`` (n,) int64, JSON ``captions``, ``length`` = n, ``frames``, ``split``, ``source``).
    Normalised with the statistics stored in the VQ checkpoint. Returns the manifest."""
    from stages.models.t2mgpt_vq import VQConfig, VQVAE
    from stages.shards.format import ShardSet, encode_sample, write_shard, write_shard_set

    ckpt = load_checkpoint(vq_checkpoint)
    if ckpt["kind"] != "t2mgpt-vq":
        raise ValueError(f"{vq_checkpoint}: a {ckpt['kind']} checkpoint, not a VQ-VAE")
    cfg = VQConfig(**ckpt["config"])
    vq = VQVAE(cfg)
    vq.load_state_dict(ckpt["model"])
    vq.eval().to(device)
    mean = ckpt["stats"]["mean"].numpy().reshape(1, -1)
    std = ckpt["stats"]["std"].numpy().reshape(1, -1)
    source = ShardSet(shards)
    splits_out: dict[str, list[tuple[bytes, dict]]] = {}
    for split in sorted(source.manifest["splits"]):
        reader = ShardSet(shards, split)
        encoded = []
        for j in range(len(reader.shard_paths())):  # one input shard in memory at a time
            keep = []
            for sample in reader.iter_shard(j):
                frames = sample["motion"].shape[0]
                if frames < max(min_length, cfg.frames_per_code) or (max_length is not None and frames > max_length):
                    continue
                keep.append((sample["__key__"], ((sample["motion"] - mean) / std).astype(np.float32), sample["json"]))
            codes = tokenize_batch(vq, [m for _, m, _ in keep], unit_length=cfg.frames_per_code,
                                   batch_size=batch_size)
            for (clip_id, motion, meta), c in zip(keep, codes):
                sample_meta = {"captions": meta.get("captions", []), "length": int(len(c)),
                               "frames": int(motion.shape[0]), "split": split, "source": meta.get("source"),
                               "fps": meta.get("fps", 20.0)}
                encoded.append(encode_sample(clip_id, {"codes": c}, sample_meta))
        if encoded:
            splits_out[split] = [write_shard(encoded[i:i + samples_per_shard], f"shard-{i // samples_per_shard:05d}")
                                 for i in range(0, len(encoded), samples_per_shard)]
    if not splits_out:
        raise ValueError(f"{shards}: no clip to tokenise (min_length={min_length}, max_length={max_length})")
    view = {"view": CODES_VIEW, "version": "1", "tensors": {"codes": {"dtype": "int64", "shape": [None]}},
            "description": f"T2M-GPT VQ codes ({cfg.frames_per_code} frames per code) of {Path(shards).name}",
            "nb_code": cfg.nb_code, "frames_per_code": cfg.frames_per_code,
            "vq": {"checkpoint": Path(vq_checkpoint).name, "step": int(ckpt["step"]), "preset": ckpt["preset"]}}
    return write_shard_set(out, view, splits_out)


# -- GPT ----------------------------------------------------------------------------------------------

@dataclass
class _CodeItems:
    """GPT training items: a code sequence and the captions that describe it."""

    codes: list[np.ndarray]
    captions: list[list[int]]      # indices into the caption table


def _load_code_items(root: Path, split: str, texts: dict[str, int], unit_length: int) -> _CodeItems:
    """One item per clip with whole-clip captions (start == end == 0) and one per time segment of
    the others (codes ``int(start fps / unit):int(end fps / unit)``, kept if non-empty), as the
    reference's ``dataset_TM_train``."""
    from stages.shards.format import ShardSet

    reader = ShardSet(root, split)
    if "codes" not in reader.manifest["dataset"]["tensors"]:
        raise ValueError(f"{root / 'shards.json'}: not a code shard set (no 'codes' tensor)")
    codes, caps = [], []
    for j in range(len(reader.shard_paths())):
        for sample in reader.iter_shard(j):
            c = np.asarray(sample["codes"], np.int64).reshape(-1)
            meta = sample["json"]
            fps = float(meta.get("fps") or 20.0)
            groups: dict[tuple[int, int] | None, list[int]] = {}
            for cap in meta.get("captions") or []:
                text = str(cap.get("text", "")).strip()
                if not text:
                    continue
                start, end = (float(cap.get(k) or 0.0) for k in ("start", "end"))
                start, end = (0.0 if math.isnan(v) else v for v in (start, end))
                span = None if start == 0.0 and end == 0.0 else (int(start * fps / unit_length),
                                                                  int(end * fps / unit_length))
                groups.setdefault(span, []).append(texts.setdefault(text, len(texts)))
            for span in sorted(groups, key=lambda s: (-1, -1) if s is None else s):
                piece = c if span is None else c[span[0]:span[1]]
                if len(piece):
                    codes.append(piece)
                    caps.append(groups[span])
    return _CodeItems(codes, caps)


def train_gpt(code_shards: str | os.PathLike, out: str | os.PathLike, *, preset: str = "tiny",
              text_encoder: str = "hashing", text_encoder_weights: str | os.PathLike | None = None,
              max_steps: int | None = None, batch_size: int | None = None, pkeep: float | None = None,
              edge_drop: bool | None = None, seed: int = 123, device: str = "cpu", resume: bool = False,
              log_every: int | None = None, val_split: str | None = "val", progress: bool = True,
              lr: float | None = None, val_every: int | None = None, save_every: int | None = None,
              tensorboard: bool = True, model_overrides: dict | None = None) -> TrainResult:
    """Train the T2M-GPT transformer on a ``t2m_codes`` shard set (train split) and its captions.

    Targets: codes (at most ``block_size - 1``, cut at the end) + End + Pad to ``block_size``; input =
    target[:-1] with each token kept with probability ``pkeep`` (``-1``: drawn per batch) and
    otherwise replaced by a uniform random code; cross-entropy on positions 0..len, per sample then
    over the batch. ``edge_drop``: with probability 1/3 drop one code at the head or the tail (the
    reference). The caption of an item is drawn uniformly. The text encoder's name and dim go into
    the checkpoint; its dim sets the model's ``clip_dim``. Validation: the loss without corruption,
    first caption, on ``val_split``.
    """
    import torch

    from stages.models.t2mgpt_gpt import GPT_PRESETS, T2MGPT
    from stages.training.losses import corrupt_codes, gpt_loss
    from stages.training.text_encoders import encode_cached, make_text_encoder

    root, out = Path(code_shards), Path(out)
    explicit = {"batch_size": batch_size, "max_steps": max_steps, "pkeep": pkeep, "edge_drop": edge_drop, "lr": lr,
                "log_every": log_every, "val_every": val_every, "save_every": save_every,
                "text_encoder": text_encoder, "model_overrides": dict(model_overrides) if model_overrides else None}
    train, ckpt = resolve_run(GPT_TRAIN_PRESETS, preset, explicit, out, resume, "t2mgpt-gpt", seed)
    cfg = GPT_PRESETS[preset]
    if train.get("model_overrides"):
        cfg = dataclasses.replace(cfg, **train["model_overrides"])
    from stages.shards.format import ShardSet

    manifest = ShardSet(root).manifest
    declared = manifest["dataset"].get("nb_code")
    if declared is not None and int(declared) != cfg.num_vq:
        raise ValueError(f"{root / 'shards.json'}: codes of a VQ with nb_code={declared}, GPT preset {preset!r} "
                         f"has num_vq={cfg.num_vq}; use matching presets")
    unit = int(manifest["dataset"].get("frames_per_code", 4))
    texts: dict[str, int] = {}
    items = _load_code_items(root, "train", texts, unit)
    if not items.codes:
        raise ValueError(f"{root}: no train clip has codes and a caption")
    val_items = None
    if val_split and val_split in manifest["splits"]:
        val_items = _load_code_items(root, val_split, texts, unit)
        if not val_items.codes:
            val_items = None
    for which in [items] + ([val_items] if val_items else []):
        top = max(int(c.max()) for c in which.codes)
        if top >= cfg.num_vq or min(int(c.min()) for c in which.codes) < 0:
            raise ValueError(f"{root}: code ids up to {top} do not fit num_vq={cfg.num_vq}")
    text_list = sorted(texts, key=texts.get)
    holder: dict[str, Any] = {}  # "features": the captions' text features, encoded in build()
    block, end_id, pad_id = cfg.block_size, cfg.num_vq, cfg.num_vq + 1
    B = int(train["batch_size"])
    train_pkeep = float(train["pkeep"])

    def targets(seqs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        tgt = np.full((len(seqs), block), pad_id, np.int64)
        lengths = np.zeros(len(seqs), np.int64)
        for r, s in enumerate(seqs):
            s = s[:block - 1]
            tgt[r, :len(s)] = s
            tgt[r, len(s)] = end_id
            lengths[r] = len(s)
        return tgt, lengths

    def batches(start: int, stop: int) -> Iterator:
        order = StepBatches(len(items.codes), B, seed)  # the global batch; rows sliced per rank below
        lo, hi = d.rank * (B // d.world), (d.rank + 1) * (B // d.world)
        for s in range(start, stop):
            rng = np.random.default_rng([seed, s, 0x6B7])
            picks = [i for _, i in order.global_items(s)]
            u_cap, u_coin, u_side = rng.random(B), rng.random(B), rng.random(B)
            seqs, text_ids = [], []
            for r, i in enumerate(picks):
                caps = items.captions[i]
                text_ids.append(caps[min(int(u_cap[r] * len(caps)), len(caps) - 1)])
                c = items.codes[i]
                if train["edge_drop"] and len(c) > 1 and u_coin[r] < 1 / 3:
                    c = c[:-1] if u_side[r] < 0.5 else c[1:]
                seqs.append(c)
            tgt, lengths = targets(seqs)
            gen = torch.Generator().manual_seed(seed64(seed, s, "corrupt"))
            inputs = corrupt_codes(torch.from_numpy(tgt[:, :-1]), train_pkeep, cfg.num_vq, gen)
            yield (inputs[lo:hi], torch.from_numpy(tgt[lo:hi]), torch.from_numpy(lengths[lo:hi]),
                   torch.as_tensor(text_ids[lo:hi], dtype=torch.long))

    def step(net, batch, _step):
        dev = d.device
        inputs, tgt, lengths, text_ids = (t.to(dev, non_blocking=True) for t in batch)
        logits = net(inputs, holder["features"][text_ids])
        return gpt_loss(logits, tgt, lengths)

    def validate(model) -> dict:
        dev = d.device
        n, loss_sum, acc_sum = 0, 0.0, 0.0
        vb = int(train["val_batch_size"])
        for first in range(0, len(val_items.codes), vb):
            seqs = val_items.codes[first:first + vb]
            tgt, lengths = targets(seqs)
            text_ids = torch.as_tensor([c[0] for c in val_items.captions[first:first + vb]], device=dev)
            tgt_t = torch.from_numpy(tgt).to(dev)
            logits = model(tgt_t[:, :-1], holder["features"][text_ids])
            loss, parts = gpt_loss(logits, tgt_t, torch.from_numpy(lengths).to(dev))
            loss_sum += float(loss) * len(seqs)
            acc_sum += float(parts["acc"]) * len(seqs)
            n += len(seqs)
        return {"loss": loss_sum / n, "acc": acc_sum / n, "samples": n}

    extra: dict[str, Any] = {}
    run_info: dict[str, Any] = {}

    def build():
        encoder = make_text_encoder(train["text_encoder"], dim=cfg.clip_dim, weights=text_encoder_weights,
                                    device=d.device)
        model_cfg = cfg if encoder.dim == cfg.clip_dim else dataclasses.replace(cfg, clip_dim=encoder.dim)
        extra["text_encoder"] = run_info["text_encoder"] = encoder.describe()
        if ckpt is not None and ckpt.get("text_encoder") != extra["text_encoder"]:
            raise ValueError(f"{out / LAST}: trained with text encoder {ckpt.get('text_encoder')}, "
                             f"not {extra['text_encoder']}")
        cache = out / f"text_cache-{encoder.name}-{encoder.dim}.pt"
        holder["features"] = encode_cached(encoder, text_list, cache if d.main else None).to(d.device)
        return T2MGPT(model_cfg), dataclasses.asdict(model_cfg)

    out.mkdir(parents=True, exist_ok=True)
    d = distributed.setup(device)
    return run(_t2mgpt_job(train, kind="t2mgpt-gpt", out=out, preset=preset, seed=seed, dist=d, build=build,
                           batches=batches, step=step, validate=validate if val_items else None,
                           resume_from=ckpt, extra=extra, run_info=run_info, seed_per_rank=True,
                           find_unused=True, progress=progress, tensorboard=tensorboard))
