"""UM-CVAE training on an ``actor`` shard set (:func:`train_umcvae`) and generation from the FiLM bank
(:func:`sample_umcvae`).

Recipe (models_dsag_umcvae.md §3.3): loss = rc + rcxyz + lambda_kl * KL, with rc the MSE of the
output representation (row 6D + translation row), rcxyz the MSE of FK joints of output and input, KL
``-0.5 sum(1 + logvar - mu^2 - e^logvar)`` summed over batch and dims (as released); AdamW (weight
decay 0.01, PyTorch's default, as ``train_cvae.py``), no scheduler. Clips are cut to ``T`` frames
(random shift per (seed, epoch, clip)); shorter clips are padded by repeating the last frame (ACTOR,
``fair = False``), so every frame counts in the loss.

rcxyz uses forward kinematics on the default SMPL-24 rest skeleton
(``stages.body.models.default_rest_offsets("smpl24")``), root-relative per frame (translation added
only with ``vertstrans``); the released code runs the SMPL layer (mesh vertices by default).

FiLM bank (§3.4): after training (and at every checkpoint) the gamma, beta of up to ``bank_size``
(60) training clips per class, the first in clip-id order, centre-cropped, model in eval mode, are
stored with the checkpoint. Generation draws z ~ N(0, I) and a bank row of the requested class (or
mixes two rows with weights (w_a, w_b)).

Runs on :mod:`stages.training.harness` (seeding, resume, DDP, checkpoints, metrics). Determinism:
the batch of step ``s`` is a pure function of (seed, s) (per-epoch permutations,
:class:`stages.training.harness.StepBatches`), the reparameterisation noise of step ``s`` is drawn for
the whole global batch from (seed, s), and torch's RNG (dropout) is re-seeded from (seed, s, rank)
before every step, so a resumed run equals an uninterrupted one.

Distributed (``torchrun``: :func:`stages.training.distributed.setup` initialises ``gloo`` / ``nccl``):
rank ``r`` of ``W`` takes rows ``[r B/W, (r+1) B/W)`` of the global batch and its rows of the noise;
the model runs in ``DistributedDataParallel`` (``find_unused_parameters``: the released layout has
unused parameters); BatchNorm statistics are summed over the ranks (so every rank normalises with the
global batch's statistics and holds the same running buffers); the summed KL is the local sum times
``W``. So W ranks follow one process's loss curve (dropout aside: its masks are per rank). Only rank
0 builds the FiLM bank and writes checkpoints and metrics.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stages.training import distributed
from stages.training.harness import Job, StepBatches, TrainResult, resolve_run, run, seed64

KIND = "umcvae"
BANK_SIZE = 60
# "paper": ACTOR's HumanAct12 command (batch 20, lr 1e-4, lambda_kl 1e-5; 5000 epochs of 1,191 clips
# = 300,000 steps at batch 20); the UM-CVAE README gives no values (models_dsag_umcvae.md §3.3, §4).
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"batch_size": 20, "lr": 1e-4, "weight_decay": 0.01, "max_steps": 300_000, "lambda_kl": 1e-5,
              "lambda_rc": 1.0, "lambda_rcxyz": 1.0, "vertstrans": False, "log_every": 100, "save_every": 5000,
              "bank_size": BANK_SIZE},
    "tiny": {"batch_size": 4, "lr": 2e-3, "weight_decay": 0.01, "max_steps": 200, "lambda_kl": 1e-5,
             "lambda_rc": 1.0, "lambda_rcxyz": 1.0, "vertstrans": False, "log_every": 10, "save_every": 100,
             "bank_size": BANK_SIZE},
}
_CADENCE = ("max_steps", "log_every", "save_every")


# -- data ---------------------------------------------------------------------------------------------

class ActorClips:
    """The train clips of an ``actor`` shard set as model inputs (J + 1, 6, T) and labels."""

    def __init__(self, shards: str | os.PathLike, frames: int, seed: int, split: str = "train"):
        from stages.shards.format import ShardSet
        from stages.shards.torch_data import ShardMapDataset

        self.root = Path(shards)
        manifest = ShardSet(self.root).manifest
        if not str(manifest["dataset"].get("view", "")).startswith("actor"):
            raise ValueError(f"{self.root / 'shards.json'}: view {manifest['dataset'].get('view')!r}, "
                             "UM-CVAE trains on an 'actor' view (actor, actor_humanact12, actor_uestc)")
        if split not in manifest["splits"]:
            raise ValueError(f"{self.root / 'shards.json'}: no {split!r} split (has {sorted(manifest['splits'])})")
        self.frames = frames
        self.ds = ShardMapDataset(self.root, split, tensors=("rot6d", "translation"), window=frames,
                                  crop="random", seed=seed)
        self.center = ShardMapDataset(self.root, split, tensors=("rot6d", "translation"), window=frames,
                                      crop="center")
        if len(self.ds) == 0:
            raise ValueError(f"{self.root}: the {split!r} split is empty")
        self.labels = np.zeros(len(self.ds), np.int64)
        self.keys = self.ds.keys() if hasattr(self.ds, "keys") else [None] * len(self.ds)
        for i in range(len(self.ds)):
            meta = self.center[i]["json"]
            conv = str(meta.get("rot6d", "rows"))
            if not conv.startswith("rows"):
                raise ValueError(f"{self.root}: clip {meta.get('clip_id')!r}: rot6d is {conv!r}, the actor view "
                                 "stores PyTorch3D rows")
            if "y" not in meta:
                raise ValueError(f"{self.root}: clip {meta.get('clip_id')!r} has no label 'y'")
            self.labels[i] = int(meta["y"])

    def __len__(self) -> int:
        return len(self.ds)

    def _x(self, sample: dict) -> np.ndarray:
        from stages.geometry.rotations import Rot6D, SixDConvention
        from stages.models.umcvae import to_actor_input

        rot = sample["rot6d"].numpy()
        trans = sample["translation"].numpy()
        if rot.shape[0] < self.frames:  # pad by repeating the last frame (ACTOR, fair = False)
            idx = np.minimum(np.arange(self.frames), rot.shape[0] - 1)
            rot, trans = rot[idx], trans[idx]
        return to_actor_input(Rot6D(rot, SixDConvention.ROWS), trans)

    def item(self, epoch: int, i: int) -> np.ndarray:
        self.ds.set_epoch(epoch)
        return self._x(self.ds[i])

    def centred(self, i: int) -> np.ndarray:
        return self._x(self.center[i])


# -- losses -------------------------------------------------------------------------------------------

def umcvae_loss(out: dict, x, skeleton, *, lambda_kl: float, lambda_rc: float = 1.0, lambda_rcxyz: float = 1.0,
                vertstrans: bool = False, world: int = 1) -> tuple[Any, dict]:
    """(mixed loss, {"rc", "rcxyz", "kl", "loss"}) (all frames valid: padding repeats frames).
    ``world``: the batch is one of ``world`` equal rank parts; KL is the local sum times ``world``,
    so its mean over the ranks is the global batch's sum."""
    import torch
    import torch.nn.functional as F

    from stages.models.umcvae import actor_joints

    rc = F.mse_loss(out["output"], x)
    rcxyz = F.mse_loss(actor_joints(out["output"], skeleton, vertstrans), actor_joints(x, skeleton, vertstrans))
    mu, logvar = out["mu"], out["logvar"]
    kl = -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp()) * world
    loss = lambda_rc * rc + lambda_rcxyz * rcxyz + lambda_kl * kl
    return loss, {"rc": rc.detach(), "rcxyz": rcxyz.detach(), "kl": kl.detach(), "loss": loss.detach()}


# -- FiLM bank ----------------------------------------------------------------------------------------

def film_bank(model, clips: ActorClips, *, per_class: int = BANK_SIZE, seed: int = 0, batch_size: int = 64) -> dict:
    """gamma, beta (N, latent) of the first ``per_class`` clips of each class (clip-id order), their
    labels (N,) and clip ids; the model in eval mode (gating dropout on only in ``released`` mode,
    then seeded from ``seed``)."""
    import torch

    rows = [int(i) for c in sorted(set(clips.labels.tolist()))
            for i in np.flatnonzero(clips.labels == c)[:per_class]]
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    gammas, betas = [], []
    state = torch.get_rng_state()
    torch.manual_seed(seed64(seed, "bank"))
    try:
        with torch.no_grad():
            for first in range(0, len(rows), batch_size):
                part = rows[first:first + batch_size]
                x = torch.from_numpy(np.stack([clips.centred(i) for i in part])).to(device)
                y = torch.from_numpy(clips.labels[part]).to(device)
                g, b = model.encoder.film(x, y)
                gammas.append(g.cpu())
                betas.append(b.cpu())
    finally:
        torch.set_rng_state(state)
        model.train(was_training)
    return {"gamma": torch.cat(gammas), "beta": torch.cat(betas),
            "labels": torch.from_numpy(clips.labels[rows].copy()),
            "keys": [str(clips.keys[i]) for i in rows]}


def bank_rows(bank: dict, action: int):
    """Indices into the bank of class ``action``'s rows."""
    idx = np.flatnonzero(bank["labels"].numpy() == int(action))
    if len(idx) == 0:
        raise ValueError(f"FiLM bank has no row of class {action} (classes: "
                         f"{sorted(set(bank['labels'].tolist()))})")
    return idx


# -- checkpoints --------------------------------------------------------------------------------------

def load_umcvae_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict:
    """A UM-CVAE checkpoint (``torch.load(weights_only=True)``; stages/training/checkpoint.py)."""
    from stages.training.checkpoint import load_checkpoint

    return load_checkpoint(path, map_location, kind=KIND)

def model_from_checkpoint(ckpt: dict, device: str = "cpu"):
    from stages.models.umcvae import UMCVAE, config_from_dict

    model = UMCVAE(config_from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return model.to(device).eval()


# -- training -----------------------------------------------------------------------------------------

def _resolve(preset: str, explicit: dict, out: Path, resume: bool, seed: int) -> tuple[dict, dict | None]:
    return resolve_run(TRAIN_PRESETS, preset, explicit, out, resume, KIND, seed, cadence=_CADENCE)


def train_umcvae(shards: str | os.PathLike, out: str | os.PathLike, *, preset: str = "tiny",
                 max_steps: int | None = None, batch_size: int | None = None, seed: int = 123,
                 device: str = "cpu", resume: bool = False, lambda_kl: float | None = None,
                 num_classes: int | None = None, progress: bool = True, lr: float | None = None,
                 log_every: int | None = None, save_every: int | None = None,
                 gating_dropout_mode: str | None = None, vertstrans: bool | None = None,
                 bank_size: int | None = None, model_overrides: dict | None = None) -> TrainResult:
    """Train UM-CVAE (``preset``: ``paper`` or ``tiny``, model and recipe) on the train split of an
    ``actor`` shard set; writes ``last.pt`` (with the FiLM bank), ``metrics.jsonl``, ``run.json``.

    ``lambda_kl``: 1e-5 (HumanAct12, the default) or 1e-6 (UESTC, BABEL). ``num_classes``: default
    max(y) + 1 of the train split. ``gating_dropout_mode``: ``"train"`` (default) or ``"released"``.
    """
    import torch

    from stages.models.umcvae import PRESETS, UMCVAE, config_from_dict, default_skeleton

    shards, out = Path(shards), Path(out)
    overrides = dict(model_overrides or {})
    if gating_dropout_mode is not None:
        overrides["gating_dropout_mode"] = gating_dropout_mode
    explicit = {"batch_size": batch_size, "max_steps": max_steps, "lambda_kl": lambda_kl, "lr": lr,
                "log_every": log_every, "save_every": save_every, "vertstrans": vertstrans, "bank_size": bank_size,
                "num_classes": num_classes, "model_overrides": overrides or None}
    train, ckpt = _resolve(preset, explicit, out, resume, seed)
    frames = int(dict(train.get("model_overrides") or {}).get("num_frames", PRESETS[preset].num_frames))
    clips = ActorClips(shards, frames, seed)
    classes = int(train["num_classes"]) if train.get("num_classes") else int(clips.labels.max()) + 1
    if clips.labels.min() < 0 or clips.labels.max() >= classes:
        raise ValueError(f"{shards}: labels {clips.labels.min()}..{clips.labels.max()} do not fit {classes} classes")
    cfg = dataclasses.replace(PRESETS[preset], num_classes=classes, **dict(train.get("model_overrides") or {}))
    config = dataclasses.asdict(cfg)
    skeleton = default_skeleton()
    out.mkdir(parents=True, exist_ok=True)

    B = int(train["batch_size"])
    d = distributed.setup(device)
    weights = {k: train[k] for k in ("lambda_kl", "lambda_rc", "lambda_rcxyz", "vertstrans")}
    lo, hi = d.rank * (B // d.world), (d.rank + 1) * (B // d.world)

    def optimizer(model):
        return torch.optim.AdamW(model.parameters(), lr=float(train["lr"]), weight_decay=float(train["weight_decay"]))

    def batches(start: int, stop: int) -> Iterator:
        order = StepBatches(len(clips), B, seed, d.rank, d.world)
        for step in range(start, stop):
            items = order.local_items(step)
            x = torch.from_numpy(np.stack([clips.item(e, i) for e, i in items])).to(d.device)
            y = torch.from_numpy(clips.labels[[i for _, i in items]]).to(d.device)
            yield x, y

    def step(net, batch, step: int):
        x, y = batch
        noise = torch.randn(B, cfg.latent_dim, generator=torch.Generator().manual_seed(seed64(seed, step, "z")))
        return umcvae_loss(net(x, y, noise[lo:hi].to(d.device)), x, skeleton, world=d.world, **weights)

    def before_ddp(model) -> None:
        from stages.training.distributed import sync_batchnorm

        sync_batchnorm(model)

    def film_bank_entry(model) -> dict:  # eval mode, no collectives, the same model on every rank
        return {"bank": film_bank(model, clips, per_class=int(train["bank_size"]), seed=seed)}

    return run(Job(kind=KIND, out=out, preset=preset, seed=seed, train=train, dist=d,
                   max_steps=int(train["max_steps"]), build=lambda: (UMCVAE(cfg), config), optimizer=optimizer,
                   batches=batches, step=step, resume_from=ckpt, same_config=lambda c: config_from_dict(c) == cfg,
                   net=_with_noise, before_ddp=before_ddp, find_unused=True, seed_per_rank=True,
                   log_every=int(train["log_every"]), save_every=int(train["save_every"]),
                   log_dtype=torch.float64, run_info={"shards": str(shards)}, snapshot=film_bank_entry,
                   save_untrained=True, progress=progress))


# -- distributed pieces ---------------------------------------------------------------------------------

def _with_noise(model):
    """A module whose ``forward(x, y, noise)`` is ``model(x, y)`` with the reparameterisation noise
    given (so that it can be one draw for the global batch, sliced per rank)."""
    import torch

    class WithNoise(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, x, y, noise):  # UMCVAE.forward with z = mu + std * noise
            out = self.inner.encoder(x, y)
            out["z"] = out["mu"] + torch.exp(0.5 * out["logvar"]) * noise
            mask = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool, device=x.device)
            out["output"] = self.inner.decoder(out["z"], out["gamma"], out["beta"], mask)
            return out

    return WithNoise(model)


# -- generation ---------------------------------------------------------------------------------------

def sample_umcvae(checkpoint_path: str | os.PathLike, action: int, *, interpolate: tuple[int, int] | None = None,
                  weights: tuple[float, float] | None = None, row: int | None = None, seed: int = 0, num: int = 1,
                  device: str = "cpu", with_joints: bool = False):
    """``num`` motions of class ``action``: (num, J + 1, 6, T) float32 in the ACTOR representation
    (row 6D + translation row). z ~ N(0, I) (seeded by ``seed``); FiLM parameters: a bank row of
    the class drawn per sample (``row``: that row, counted within the class), or with
    ``interpolate=(a, b)`` (rows within the class) the mix ``w_a bank[a] + w_b bank[b]`` of gamma
    and beta (``weights``, default (0.5, 0.5)). ``with_joints``: also return joints (num, T, J, 3)
    by forward kinematics on the default SMPL-24 rest skeleton (translation row added)."""
    import torch

    from stages.geometry.kinematics import forward_kinematics
    from stages.models.umcvae import default_skeleton, from_actor_output

    ckpt = load_umcvae_checkpoint(checkpoint_path)
    model = model_from_checkpoint(ckpt, device)
    bank = ckpt.get("bank")
    if not bank:
        raise ValueError(f"{checkpoint_path}: the checkpoint has no FiLM bank")
    rows = bank_rows(bank, action)
    rng = np.random.default_rng([int(seed), 0xF11])
    gen = torch.Generator().manual_seed(int(seed))
    z = torch.randn(num, model.cfg.latent_dim, generator=gen)
    gamma_all, beta_all = bank["gamma"].float(), bank["beta"].float()
    if interpolate is not None:
        a, b = (int(v) for v in interpolate)
        wa, wb = (0.5, 0.5) if weights is None else (float(weights[0]), float(weights[1]))
        for v in (a, b):
            if not 0 <= v < len(rows):
                raise ValueError(f"{checkpoint_path}: class {action} has {len(rows)} bank rows, not row {v}")
        gamma = (wa * gamma_all[rows[a]] + wb * gamma_all[rows[b]]).expand(num, -1)
        beta = (wa * beta_all[rows[a]] + wb * beta_all[rows[b]]).expand(num, -1)
    else:
        if row is not None and not 0 <= int(row) < len(rows):
            raise ValueError(f"{checkpoint_path}: class {action} has {len(rows)} bank rows, not row {row}")
        pick = rows[np.full(num, int(row))] if row is not None else rows[rng.integers(0, len(rows), num)]
        gamma, beta = gamma_all[pick], beta_all[pick]
    with torch.no_grad():
        out = model.decode(z.to(device), gamma.to(device), beta.to(device)).cpu().numpy().astype(np.float32)
    if not with_joints:
        return out
    skel = default_skeleton()
    joints = []
    for motion in out:
        rot6d, trans = from_actor_output(motion)
        off = skel.offsets.copy()
        off[0] = 0.0  # root-relative, then the translation row
        joints.append(forward_kinematics(rot6d.to_matrix(), off, skel.parents, root_translation=trans))
    return out, np.stack(joints).astype(np.float32)
