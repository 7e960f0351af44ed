"""DSAG training (:func:`train_dsag`) and sampling (:func:`sample_dsag`) on a ``dsag`` shard set.

Recipe (models_dsag_umcvae.md §2.3): output 6D (interleaved columns) -> Gram-Schmidt -> FK with each
person's rest skeleton (``mean_pose``, ``dsag52`` parents) -> local 3D joints. Loss::

    10 (L1_3D,body + 10 L1_6D,body + 10 L1_6D,legs + L1_3D,hand + L1_6D,hand) + w_KL KL + L1_root + 2 L1_len

masked L1s (per person and frame, the view's ``mask``; the root mask from the root's own length, as
released), the leg term on joints 1,2,4,5,7,8,10,11 of the leg-class samples only (mean over the
batch), the length-code L1 unmasked. ``kl="constant"``: w_KL = 0.1 (the released trainer);
``"cyclic"``: 0 -> 0.1 linear ramps, 5 cycles per epoch, ramp ratio 0.6 (the paper / MUGL).
Adam (lr 1.5e-2, weight decay 1e-3), StepLR(20 epochs, 0.5) stepped per epoch while epoch < 170.

Runs on :mod:`stages.training.harness` (seeding, resume, DDP, checkpoints, metrics): the batch of
step ``s`` is a pure function of (seed, s) and torch is re-seeded from (seed, step) before every step,
so a resumed run continues the same curve. DDP with ``find_unused_parameters`` (the released layout
has unused modules), and W ranks compute what one process computes on the same global batch: the
BatchNorms normalise with global-batch statistics (:func:`stages.training.distributed.sync_batchnorm`),
the masked L1s divide by the global mask count (``dsag_loss(count=...)``) and the reparameterisation
noise is rank ``r``'s rows of the step's global draw (:class:`_Noised`).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stages.training import distributed
from stages.training.harness import Job, StepBatches, StepSampler, TrainResult, resolve_run, run

KIND = "dsag"
LEG_JOINTS = (1, 2, 4, 5, 7, 8, 10, 11)  # pose.py loss_function `leg` (§2.3)
# NTU action ids of the released leg_cls [23, 25, 87, 88, 90] read in the 94-class index (§2.1):
# kicking something, hopping, run on the spot, butt kicks, side kick.
LEG_ACTIONS = (24, 26, 99, 100, 102)

DSAG_TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    # pose.py: Adam 1.5e-2, wd 1e-3, batch 100, 400 epochs, StepLR(20, 0.5) while epoch < 170
    "paper": {"batch_size": 100, "lr": 1.5e-2, "weight_decay": 1e-3, "epochs": 400, "max_steps": None,
              "lr_step_epochs": 20, "lr_gamma": 0.5, "lr_stop_epoch": 170, "kl": "constant", "kl_weight": 0.1,
              "kl_cycles": 5, "kl_ratio": 0.6, "log_every": 50, "save_every": 1000},
    "tiny": {"batch_size": 4, "lr": 2e-3, "weight_decay": 0.0, "epochs": 100, "max_steps": 200,
             "lr_step_epochs": 1000, "lr_gamma": 0.5, "lr_stop_epoch": 170, "kl": "constant", "kl_weight": 0.1,
             "kl_cycles": 5, "kl_ratio": 0.6, "log_every": 10, "save_every": 100},
}
_CADENCE = ("max_steps", "log_every", "save_every")
TENSORS = ("x", "rot6d", "mean_pose", "root_residual", "wrists", "length_code", "mask")


# -- schedules ----------------------------------------------------------------------------------------

def lr_factor(step: int, steps_per_epoch: int, step_epochs: int, gamma: float, stop_epoch: int) -> float:
    """StepLR stepped once per epoch while epoch < ``stop_epoch``: ``gamma ** (min(epoch, stop) // step)``."""
    epoch = step // max(1, steps_per_epoch)
    return float(gamma) ** (min(epoch, stop_epoch) // step_epochs)


def kl_weight(step: int, steps_per_epoch: int, mode: str, stop: float = 0.1, cycles: int = 5,
              ratio: float = 0.6) -> float:
    """λ_KL at ``step``: ``constant`` = ``stop``; ``cyclic`` = ``frange_cycle_linear`` within each epoch
    (``cycles`` linear ramps 0 -> ``stop`` over ``ratio`` of each cycle, then flat)."""
    if mode == "constant":
        return float(stop)
    if mode != "cyclic":
        raise ValueError(f"kl must be 'constant' or 'cyclic', not {mode!r}")
    period = max(1, steps_per_epoch) / cycles
    within = (step % max(1, steps_per_epoch)) % period
    return float(stop) * min(within / (period * ratio), 1.0)


# -- labels, masks, losses ----------------------------------------------------------------------------

def class_index(y: int, label_space: dict | None) -> int:
    """The model's 0-based class index of a label (``ntu1``, ``coarse1``, ``fine1`` labels are
    1-based, as DSAG's ``pose.py`` reads them; stages/xpose/selection.py)."""
    from stages.xpose.selection import first_class_id

    return int(y) - first_class_id((label_space or {}).get("space"))


def leg_class_indices(label_space: dict | None) -> tuple[int, ...]:
    """Class indices of :data:`LEG_ACTIONS` in a label space (none outside NTU)."""
    ls = label_space or {}
    if ls.get("dataset", "ntu") != "ntu":
        return ()
    if ls.get("space") == "position0":
        from stages.xpose.selection import CLASS_LISTS

        ids = CLASS_LISTS.get(ls.get("class_list", "released94"), ())
        return tuple(ids.index(a) for a in LEG_ACTIONS if a in ids)
    return tuple(a - 1 for a in LEG_ACTIONS)


def root_mask(root):
    """(N, T) mask from the root's own length (pose.py ``getLengthMask``): L = the last t >= 1 whose
    frame sum differs from frame t-1 (1 if none); frames t < L count."""
    import torch

    s = root.sum(-1)
    change = torch.zeros_like(s, dtype=torch.bool)
    change[:, 1:] = s[:, 1:] != s[:, :-1]
    t = torch.arange(s.shape[1], device=root.device)
    length = torch.where(change, t, torch.ones_like(t)).amax(1).clamp(min=1)
    return t[None] < length[:, None]


def _masked_l1(pred, target, mask, count=None):
    m = mask.to(pred.dtype).expand_as(pred)
    n = m.sum() if count is None else count(m.sum().detach())
    return ((pred - target).abs() * m).sum() / (n + 1e-7)


def dsag_loss(out: dict, batch: dict, parents, kl_w: float, count=None) -> tuple[Any, dict]:
    """The §2.3 total and its parts (detached) for model outputs ``out`` and a prepared ``batch``.
    ``count``: maps this batch's mask count to the masked L1s' divisor (None: itself; DDP: the mean
    count over ranks, so the mean of the ranks' losses is the global batch's loss)."""
    import torch

    from stages.models.dsag import fk_torch, rot6d_to_matrix_torch

    six = torch.cat([out["body6d"], out["hand6d"]], 3)                   # (N, T, P, 52, 6)
    joints = fk_torch(rot6d_to_matrix_torch(six), batch["mean_pose"][:, None], parents)
    mask = batch["mask"][..., None, None]                                # (N, T, P, 1, 1)
    x, r6 = batch["x"], batch["rot6d"]
    parts = {
        "l3d_body": _masked_l1(joints[..., :22, :], x[..., :22, :], mask, count),
        "l3d_hand": _masked_l1(joints[..., 22:, :], x[..., 22:, :], mask, count),
        "l6d_body": _masked_l1(out["body6d"], r6[..., :22, :], mask, count),
        "l6d_hand": _masked_l1(out["hand6d"], r6[..., 22:, :], mask, count),
    }
    leg = list(LEG_JOINTS)
    m = mask.to(six.dtype).expand_as(out["body6d"][..., leg, :])
    per_sample = ((out["body6d"][..., leg, :] - r6[..., leg, :]).abs() * m).sum((1, 2, 3, 4)) / (
        m.sum((1, 2, 3, 4)) + 1e-7)
    parts["leg6d"] = (per_sample * batch["leg"]).mean()
    parts["root"] = _masked_l1(out["root"], batch["root"], batch["root_mask"][..., None], count)
    parts["length"] = (out["length_code"] - batch["length_code"]).abs().mean()
    parts["kl"] = out["kl"]
    loss = (10 * (parts["l3d_body"] + 10 * parts["l6d_body"] + 10 * parts["leg6d"] + parts["l3d_hand"]
                  + parts["l6d_hand"]) + kl_w * parts["kl"] + parts["root"] + 2 * parts["length"])
    return loss, {"loss": loss.detach(), "kl_weight": torch.tensor(kl_w), **{k: v.detach() for k, v in parts.items()}}


def prepare_batch(samples: list[dict], num_classes: int, legs: tuple[int, ...], device: str) -> dict:
    """Stack ``dsag`` view samples into the model inputs and loss targets."""
    import torch

    st = {k: torch.stack([s[k] for s in samples]).float().to(device) for k in TENSORS if k != "mask"}
    mask = torch.stack([s["mask"] for s in samples]).to(device)
    idx = [class_index(s["json"]["y"], s["json"].get("label_space")) for s in samples]
    bad = [(s["__key__"], i) for s, i in zip(samples, idx) if not 0 <= i < num_classes]
    if bad:
        raise ValueError(f"clip {bad[0][0]}: class index {bad[0][1]} outside 0..{num_classes - 1}")
    n, T, P = st["x"].shape[:3]
    r6 = st["rot6d"]
    return {"x": st["x"], "rot6d": r6, "mean_pose": st["mean_pose"], "mask": mask,
            "body_in": r6[:, :, :, :22].reshape(n, T, -1), "hand_in": r6[:, :, :, 22:].reshape(n, T, -1),
            "rot": r6[:, 0, 0, 0], "root": st["root_residual"], "root_mask": root_mask(st["root_residual"]),
            "wrists": st["wrists"], "length_code": st["length_code"],
            "y": torch.nn.functional.one_hot(torch.tensor(idx), num_classes).float().to(device),
            "leg": torch.tensor([float(i in legs) for i in idx], device=device)}


def _forward(net, b: dict, eps) -> dict:
    return net(b["body_in"], b["hand_in"], b["y"], b["rot"], b["root"], b["length_code"], b["wrists"], eps)


def _noised(model):
    """``model`` wrapped so that its forward takes the reparameterisation noise ``eps`` (N, latent)
    as a last argument (DSAG.forward draws its own; the same computation otherwise)."""
    import torch

    from stages.models.dsag import gaussian_parameters, log_normal, log_normal_mixture

    class _Noised(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, body6d, hand6d, y_onehot, rot, root, length_code, wrists, eps) -> dict:
            m, n = self.inner, body6d.shape[0]
            feats = torch.cat([m.encode_body(body6d).reshape(n, -1), m.encode_hand(hand6d).reshape(n, -1),
                               m.encode_root(root), m.encode_wrists(wrists), m.encode_length(length_code),
                               rot, y_onehot], 1)
            mean, var = gaussian_parameters(m.hidden2latent(feats), dim=1)
            z = mean + var.sqrt() * eps
            pm, pv = m.prior()
            kl = (log_normal(z, mean, var) - log_normal_mixture(z, pm, pv)).mean()
            return {**m.decode(z, rot, y_onehot), "kl": kl, "z": z}

    return _Noised(model)


# -- checkpoints ----------------------------------------------------------------------------------------

def load_dsag_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict:
    """A DSAG checkpoint (``torch.load(weights_only=True)``; stages/training/checkpoint.py)."""
    from stages.training.checkpoint import load_checkpoint

    return load_checkpoint(path, map_location, kind=KIND)


def _resolve(preset: str, explicit: dict, out: Path, resume: bool, seed: int) -> tuple[dict, dict | None]:
    return resolve_run(DSAG_TRAIN_PRESETS, preset, explicit, out, resume, KIND, seed, cadence=_CADENCE)


class _Items:
    """Map-style dataset over (epoch, index) items."""

    def __init__(self, ds):
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, item: tuple[int, int]) -> dict:
        return self.ds[item[1]]


def _as_list(items: list) -> list:
    return items


# -- training --------------------------------------------------------------------------------------------

def train_dsag(shards: str | os.PathLike, out: str | os.PathLike, *, preset: str = "tiny",
               max_steps: int | None = None, batch_size: int | None = None, seed: int = 123,
               device: str = "cpu", resume: bool = False, kl: str | None = None, progress: bool = True,
               lr: float | None = None, num_classes: int | None = None, log_every: int | None = None,
               save_every: int | None = None, num_workers: int = 0, tensorboard: bool = False,
               split: str = "train") -> TrainResult:
    """Train DSAG on the ``split`` clips of a ``dsag`` shard set; writes ``last.pt``, ``metrics.jsonl``
    and ``run.json`` into ``out``. ``max_steps`` None: ``epochs`` x steps per epoch (n // batch).
    ``num_classes`` None: the label space's ``num_classes`` (else the largest index + 1)."""
    import torch

    from schemas.skeletons import get_skeleton
    from stages.models.dsag import DSAG_PRESETS, build_dsag, config_from_dict
    from stages.shards.torch_data import ShardMapDataset

    shards, out = Path(shards), Path(out)
    explicit = {"max_steps": max_steps, "batch_size": batch_size, "kl": kl, "lr": lr, "num_classes": num_classes,
                "log_every": log_every, "save_every": save_every}
    train, ckpt = _resolve(preset, explicit, out, resume, seed)
    if train["kl"] not in ("constant", "cyclic"):
        raise ValueError(f"kl must be 'constant' or 'cyclic', not {train['kl']!r}")
    base = DSAG_PRESETS[preset]
    ds = ShardMapDataset(shards, split, tensors=TENSORS, window=base.frames, crop="start", min_length=1)
    if len(ds) == 0:
        raise ValueError(f"{shards}: no {split} clip")
    first = ds[0]
    if first["x"].shape[0] != base.frames or first["x"].shape[1] != base.persons:
        raise ValueError(f"{shards}: clip {first['__key__']} has x {tuple(first['x'].shape)}, DSAG needs "
                         f"({base.frames}, {base.persons}, 52, 3)")
    space = first["json"].get("label_space")
    if train.get("num_classes") is None:
        declared = (space or {}).get("num_classes")
        if declared is None:
            declared = 1 + max(class_index(ds[i]["json"]["y"], space) for i in range(len(ds)))
        train["num_classes"] = int(declared)
    cfg = dataclasses.replace(base, num_classes=int(train["num_classes"]))
    config = dataclasses.asdict(cfg)
    legs = leg_class_indices(space)
    parents = get_skeleton("dsag52").parents
    B = int(train["batch_size"])
    per_epoch = max(1, len(ds) // B)
    total = int(train["max_steps"]) if train.get("max_steps") else int(train["epochs"]) * per_epoch
    d = distributed.setup(device)
    rows = slice(d.rank * (B // d.world), (d.rank + 1) * (B // d.world))  # this rank's rows of the global batch
    mask_count = None
    if d.world > 1:
        import torch.distributed as dist

        def mask_count(local):  # the mean mask count over ranks (a constant: no gradient)
            total = local.clone()
            dist.all_reduce(total)
            return total / d.world

    def optimizer(model):
        return torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=float(train["lr"]),
                                weight_decay=float(train["weight_decay"]))

    def scheduler(opt):  # StepLR per epoch while epoch < lr_stop_epoch
        step_epochs, gamma, stop = int(train["lr_step_epochs"]), float(train["lr_gamma"]), int(train["lr_stop_epoch"])
        return torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, per_epoch, step_epochs, gamma, stop))

    def batches(start: int, stop: int) -> Iterator:
        from torch.utils.data import DataLoader

        order = StepBatches(len(ds), B, seed, d.rank, d.world)
        for samples in DataLoader(_Items(ds), batch_sampler=StepSampler(order, start, stop), collate_fn=_as_list,
                                  num_workers=num_workers):
            yield prepare_batch(samples, cfg.num_classes, legs, d.device)

    def step(net, b: dict, step: int):
        # the global batch's noise (one draw per step, as one process draws it), this rank's rows
        eps = torch.randn(B, cfg.latent_dim)[rows]
        w = kl_weight(step, per_epoch, train["kl"], float(train["kl_weight"]), int(train["kl_cycles"]),
                      float(train["kl_ratio"]))
        return dsag_loss(_forward(net, b, eps.to(d.device)), b, parents, w, mask_count)

    def before_ddp(model) -> None:
        from stages.training.distributed import sync_batchnorm

        sync_batchnorm(model)

    extra = {"rest": first["mean_pose"].float(), "view_rot": first["rot6d"][0, 0, 0].float(),
             "label_space": json.dumps(space, sort_keys=True), "steps_per_epoch": per_epoch}
    run_info = {"clips": len(ds), "steps_per_epoch": per_epoch, "max_steps": total, "leg_classes": list(legs)}
    return run(Job(kind=KIND, out=out, preset=preset, seed=seed, train=train, dist=d, max_steps=total,
                   build=lambda: (build_dsag(cfg), config), optimizer=optimizer, scheduler=scheduler,
                   batches=batches, step=step, resume_from=ckpt, same_config=lambda c: config_from_dict(c) == cfg,
                   net=_noised, before_ddp=before_ddp, find_unused=True, log_every=max(1, int(train["log_every"])),
                   save_every=max(1, int(train["save_every"])), log_fields=lambda step: {"epoch": step // per_epoch},
                   run_info=run_info, extra=extra, progress=progress, tensorboard=tensorboard))


# -- sampling --------------------------------------------------------------------------------------------

def sample_dsag(checkpoint_path: str | os.PathLike, action: int, *, persons: int = 2, seed: int = 0, num: int = 1,
                rest: np.ndarray | None = None, view_rot: np.ndarray | None = None, device: str = "cpu") -> dict:
    """``num`` motions of class index ``action`` (the model's 0-based index). z: a uniformly drawn
    mixture component, z ~ N(mu_k, var_k) (§2.4); view ``rot`` and rest skeleton default to those
    stored in the checkpoint (the first training clip's). Returns numpy arrays: ``joints`` (num, T,
    persons, 52, 3) via FK plus the root trajectory (person 1: root[:3]; person 2: root[:3] + residual),
    ``joints_local`` (no root), ``rot6d`` (interleaved columns), ``root`` (num, T, 6), ``length_code``
    (num, T), ``length`` (num,) = steps with code <= 0.975."""
    import torch

    from schemas.skeletons import get_skeleton
    from stages.models.dsag import build_dsag, config_from_dict, fk_torch, length_from_code, rot6d_to_matrix_torch

    ckpt = load_dsag_checkpoint(checkpoint_path)
    cfg = config_from_dict(ckpt["config"])
    if not 0 <= int(action) < cfg.num_classes:
        raise ValueError(f"{checkpoint_path}: action {action} outside 0..{cfg.num_classes - 1}")
    if not 1 <= persons <= cfg.persons:
        raise ValueError(f"{checkpoint_path}: persons must be 1..{cfg.persons}, got {persons}")
    model = build_dsag(cfg)
    model.load_state_dict(ckpt["model"])
    model.eval().to(device)
    rest_t = torch.as_tensor(ckpt["rest"] if rest is None else np.asarray(rest, np.float32)).float().to(device)
    if rest_t.ndim == 2:
        rest_t = rest_t.expand(cfg.persons, *rest_t.shape)
    rot = torch.as_tensor(ckpt["view_rot"] if view_rot is None else np.asarray(view_rot, np.float32)).float()
    gen = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        z = model.sample_latent(num, generator=gen).to(device)
        onehot = torch.nn.functional.one_hot(torch.full((num,), int(action)), cfg.num_classes).float().to(device)
        o = model.decode(z, rot.to(device).expand(num, 6), onehot)
        six = torch.cat([o["body6d"], o["hand6d"]], 3)
        local = fk_torch(rot6d_to_matrix_torch(six), rest_t[None, None], get_skeleton("dsag52").parents)
        root = o["root"]
        trans = torch.stack([root[..., :3]] + [root[..., :3] + root[..., 3 * p:3 * p + 3]
                                               for p in range(1, cfg.persons)], 2)
        joints = local + trans[..., None, :]
    code = o["length_code"][..., 0].cpu().numpy()
    return {"joints": joints[:, :, :persons].cpu().numpy(), "joints_local": local[:, :, :persons].cpu().numpy(),
            "rot6d": six[:, :, :persons].cpu().numpy(), "root": root.cpu().numpy(), "length_code": code,
            "length": length_from_code(code), "action": int(action), "rot6d_convention": "interleaved_columns"}
