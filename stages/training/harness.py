"""The training harness every trainer runs on (T2M-GPT VQ and GPT, UM-CVAE, DSAG): a :class:`Job`
says what is model-specific (the model, its optimiser, its batches, its step and its validation);
:func:`run` does the rest once: seeding, resume, DDP, checkpoints, metrics and the progress bar.

Determinism: the batch of step ``s`` should be a pure function of (seed, s) (:class:`StepBatches`:
clip order = concatenated per-epoch permutations drawn from (seed, epoch), global batch ``s`` =
stream positions ``[s B, (s+1) B)``); torch's RNG is re-seeded from (seed, step) before every step.
So a resumed run continues the same loss curve and any number of DDP ranks sees the same global
batches: rank ``r`` of ``W`` takes rows ``[r B/W, (r+1) B/W)``. Only rank 0 writes.

A run folder holds ``last.pt``, ``best.pt`` (with validation: the lowest validation loss),
``metrics.jsonl`` and ``run.json``. No torch import at module level.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import random
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from stages.training.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from stages.training.distributed import Dist, barrier

LAST, BEST, METRICS, RUN = "last.pt", "best.pt", "metrics.jsonl", "run.json"
# set on resume from the command line without conflicting with the checkpoint
CADENCE = ("max_steps", "log_every", "val_every", "save_every")


@dataclass(frozen=True)
class TrainParams:
    """The settings every training stage takes (``[params.<stage>]``); the stages' params add theirs."""

    preset: Literal["tiny", "paper"] = "tiny"
    max_steps: int = 300
    batch_size: int = 32
    seed: int = 123


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    last: Path
    best: Path | None
    metrics: Path


# -- seeds and batch order ----------------------------------------------------------------------------

def seed64(*parts: Any) -> int:
    """A 63-bit seed from any values: the same in every process (BLAKE2b of their repr)."""
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8, person=b"motionpipe-seed").digest()
    return int.from_bytes(digest, "little") >> 1


class StepBatches:
    """Which samples step ``s`` uses: positions ``[s B, (s+1) B)`` of the concatenated per-epoch
    permutations of ``n`` samples; this rank's part is rows ``[r B/W, (r+1) B/W)``."""

    def __init__(self, n: int, batch: int, seed: int, rank: int = 0, world: int = 1):
        self.n, self.batch, self.seed, self.rank, self.world = n, batch, seed, rank, world
        self.local = batch // world
        self._perms: dict[int, np.ndarray] = {}

    def _perm(self, epoch: int) -> np.ndarray:
        perm = self._perms.get(epoch)
        if perm is None:
            if len(self._perms) > 4:
                self._perms.clear()
            perm = self._perms[epoch] = np.random.default_rng([self.seed, epoch, 0x5EED]).permutation(self.n)
        return perm

    def global_items(self, step: int) -> list[tuple[int, int]]:
        return self._items(step * self.batch, self.batch)

    def local_items(self, step: int) -> list[tuple[int, int]]:
        return self._items(step * self.batch + self.rank * self.local, self.local)

    def _items(self, first: int, count: int) -> list[tuple[int, int]]:
        out = []
        for p in range(first, first + count):
            epoch, within = divmod(p, self.n)
            out.append((epoch, int(self._perm(epoch)[within])))
        return out


class StepSampler:
    """A DataLoader batch sampler: the local (epoch, index) items of steps ``start .. stop-1``."""

    def __init__(self, batches: StepBatches, start: int, stop: int):
        self.batches, self.start, self.stop = batches, start, stop

    def __iter__(self):
        for step in range(self.start, self.stop):
            yield self.batches.local_items(step)

    def __len__(self) -> int:
        return max(0, self.stop - self.start)


# -- the run's settings -------------------------------------------------------------------------------

def resolve_run(presets: dict, preset: str, explicit: dict, out: Path, resume: bool, kind: str, seed: int,
                cadence: tuple[str, ...] | None = None) -> tuple[dict, dict | None]:
    """The run's hyper-parameters (preset + explicit values, or the checkpoint's on resume) and the
    checkpoint to resume from (None for a fresh run); ``cadence``: the settings a resume may change
    (default :data:`CADENCE`: steps, logging, validation and saving intervals)."""
    if preset not in presets:
        raise ValueError(f"preset must be one of {sorted(presets)}, not {preset!r}")
    last = out / LAST
    if last.exists() and not resume:
        raise ValueError(f"{last}: a checkpoint exists; pass resume=True (--resume) or another output folder")
    if resume and last.exists():
        ckpt = load_checkpoint(last)
        if ckpt["kind"] != kind:
            raise ValueError(f"{last}: a {ckpt['kind']} checkpoint, cannot resume {kind}")
        train = dict(ckpt["train"])
        for k, v in explicit.items():
            if v is None:
                continue
            if k in (CADENCE if cadence is None else cadence):
                train[k] = v
            elif _plain(v) != _plain(train.get(k)):
                raise ValueError(f"{last}: resuming with {k}={v!r}, the checkpoint was trained with "
                                 f"{k}={train.get(k)!r}")
        if ckpt["preset"] != preset:
            raise ValueError(f"{last}: trained with preset {ckpt['preset']!r}, not {preset!r}")
        if int(ckpt["seed"]) != int(seed):
            raise ValueError(f"{last}: trained with seed {ckpt['seed']}, not {seed}")
        return train, ckpt
    train = {**presets[preset], **{k: v for k, v in explicit.items() if v is not None}}
    return {k: _plain(v) for k, v in train.items()}, None


def _plain(v: Any) -> Any:
    return list(_plain(x) for x in v) if isinstance(v, (list, tuple)) else v


def rank_mean(sums: dict, count: int, world: int, dtype=None, device=None) -> dict[str, float]:
    """The logged loss parts: each summed part over ``count`` steps, averaged, then averaged over
    the ranks (all-reduce) when ``world > 1``."""
    import torch

    names = sorted(sums)
    vec = torch.stack([(sums[k].float() if dtype is None else sums[k].to(dtype)).to(device or sums[k].device)
                       for k in names]) / count
    if world > 1:
        import torch.distributed as dist

        dist.all_reduce(vec)
        vec /= world
    return dict(zip(names, vec.tolist()))


# -- logging ------------------------------------------------------------------------------------------

class _Metrics:
    """JSON lines (rank 0), plus TensorBoard scalars when ``torch.utils.tensorboard`` imports."""

    def __init__(self, out: Path, main: bool, resume_step: int | None, tensorboard: bool):
        self.path = out / METRICS
        self.main = main
        self.tb = None
        if not main:
            return
        if resume_step is None:
            self.path.write_text("")
        else:  # drop entries written after the checkpoint we resume from
            kept = []
            if self.path.exists():
                for line in self.path.read_text().splitlines():
                    if line.strip() and json.loads(line).get("step", 0) <= resume_step:
                        kept.append(line + "\n")
            self.path.write_text("".join(kept))
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except Exception:  # tensorboard is optional
                SummaryWriter = None
            if SummaryWriter is not None:
                self.tb = SummaryWriter(str(out / "tb"))

    def write(self, entry: dict) -> None:
        if not self.main:
            return
        with open(self.path, "a") as f:
            f.write(json.dumps(entry, sort_keys=True) + "\n")
        if self.tb is not None:
            for k, v in entry.items():
                if isinstance(v, float) and k not in ("step",):
                    self.tb.add_scalar(f"{entry.get('split', 'train')}/{k}", v, entry["step"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


class _Progress:
    """A rich progress bar with the loss and it/s (rank 0, ``enabled``)."""

    def __init__(self, enabled: bool, title: str, start: int, total: int):
        self.bar = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("loss {task.fields[loss]}"), TextColumn("{task.fields[speed]} it/s"),
                            TimeRemainingColumn())
        self.bar.start()
        self.task = self.bar.add_task(title, total=total, completed=start, loss="-", speed="-")

    def update(self, step: int, loss: float | None = None, speed: float | None = None) -> None:
        if self.bar is None:
            return
        fields = {}
        if loss is not None:
            fields["loss"] = f"{loss:.4f}"
        if speed is not None:
            fields["speed"] = f"{speed:.2f}"
        self.bar.update(self.task, completed=step, **fields)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


# -- the job and its run ------------------------------------------------------------------------------

@dataclass
class Job:
    """One training run: the trainer's model-specific parts; :func:`run` runs it."""

    kind: str                                    # the checkpoint kind (checkpoint.KINDS)
    out: Path
    preset: str
    seed: int
    train: dict                                  # hyper-parameters (JSON-able), saved in the checkpoint
    dist: Dist                                   # distributed.setup(device)
    max_steps: int                               # train until this step
    build: Callable[[], tuple[Any, dict]]        # -> (model, model config dict); called after seeding
    optimizer: Callable[[Any], Any]              # model -> torch optimiser
    batches: Callable[[int, int], Iterator]      # (start, stop) -> this rank's batches of those steps
    step: Callable[[Any, Any, int], tuple]       # (net, batch, step) -> (loss, {part: detached tensor})
    scheduler: Callable[[Any], Any] | None = None    # optimiser -> LR scheduler, stepped every step
    validate: Callable[[Any], dict] | None = None    # (model, eval mode, no grad) -> {"loss": ..., ...}
    resume_from: dict | None = None              # the checkpoint resolve_run returned
    same_config: Callable[[dict], bool] | None = None  # the checkpoint's config fits (default: equal dicts)
    net: Callable[[Any], Any] | None = None      # model -> the module the steps call (default: the model)
    before_ddp: Callable[[Any], None] | None = None  # model -> None: make it see the global batch
    find_unused: bool = False                    # DistributedDataParallel's find_unused_parameters
    seed_per_rank: bool = False                  # re-seed torch per (step, rank) (dropout) or per step
    log_every: int = 1
    val_every: int = 1
    save_every: int = 1
    log_fields: Callable[[int], dict] | None = None  # step -> more entries of a train metrics line
    log_dtype: Any = None                        # dtype of the logged means (None: float32)
    run_info: dict = field(default_factory=dict)  # more entries of run.json (read after build)
    extra: dict = field(default_factory=dict)    # more checkpoint entries (read at each save)
    # model -> checkpoint entries computed at each save (UM-CVAE's FiLM bank), in place of the
    # validation record (best_val, val_loss)
    snapshot: Callable[[Any], dict] | None = None
    save_untrained: bool = False                 # a fresh run of 0 steps saves the initial model
    progress: bool = True
    tensorboard: bool = False


def _ddp(net, d: Dist, find_unused: bool):
    """``net`` in DistributedDataParallel; ranks hold identical buffers by construction (the
    trainers' ``before_ddp``), so buffers are not synced on forward."""
    import torch
    from torch.nn.parallel import DistributedDataParallel

    known = inspect.signature(DistributedDataParallel).parameters
    sync = "forward_sync_buffers" if "forward_sync_buffers" in known else "broadcast_buffers"
    ids = [torch.device(d.device).index] if d.device.startswith("cuda") else None
    return DistributedDataParallel(net, device_ids=ids, find_unused_parameters=find_unused, **{sync: False})


def run(job: Job) -> TrainResult:
    """Train ``job`` from its start (0, or the resumed checkpoint's step) to ``job.max_steps``."""
    import torch

    d, out, train, ckpt = job.dist, job.out, job.train, job.resume_from
    if train["batch_size"] % d.world:
        raise ValueError(f"batch_size {train['batch_size']} is not divisible by the {d.world} ranks")
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(job.seed)
    random.seed(job.seed)
    np.random.seed(job.seed % (1 << 32))
    model, config = job.build()
    model.to(d.device)
    optimizer = job.optimizer(model)
    scheduler = job.scheduler(optimizer) if job.scheduler is not None else None
    start, best_val = 0, None
    if ckpt is not None:
        if not (ckpt["config"] == config if job.same_config is None else job.same_config(ckpt["config"])):
            raise ValueError(f"{out / LAST}: model config {ckpt['config']} differs from {config}")
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        if scheduler is not None:
            scheduler.load_state_dict(ckpt["scheduler"])
        start, best_val = int(ckpt["step"]), ckpt.get("best_val")
        set_rng_state(ckpt["rng"])
    net = model if job.net is None else job.net(model)
    if d.world > 1:
        if job.before_ddp is not None:
            job.before_ddp(model)
        net = _ddp(net, d, job.find_unused)
    if d.main:
        info = {"kind": job.kind, "preset": job.preset, "config": config, "train": train, "seed": job.seed,
                "world_size": d.world, **job.run_info}
        (out / RUN).write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
    metrics = _Metrics(out, d.main, start if ckpt is not None else None, job.tensorboard)
    bar = _Progress(job.progress and d.main, job.kind, start, job.max_steps)
    max_steps = job.max_steps

    def save(step: int, val_loss: float | None, best: bool) -> None:
        if not d.main:
            return
        entries = {"best_val": best_val, "val_loss": val_loss} if job.snapshot is None else job.snapshot(model)
        state = {"kind": job.kind, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 **({} if scheduler is None else {"scheduler": scheduler.state_dict()}), "step": step,
                 "config": config, "preset": job.preset, "train": train, "seed": job.seed, "rng": rng_state(),
                 **entries, "world_size": d.world, **job.extra}
        save_checkpoint(out / LAST, state)
        if best:
            save_checkpoint(out / BEST, state)

    sums: dict[str, Any] = {}
    count, tick, tick_step, last_val = 0, time.perf_counter(), start, None
    try:
        batches = job.batches(start, max_steps)
        for step in range(start, max_steps):
            batch = next(batches)
            torch.manual_seed(seed64(job.seed, step, d.rank if job.seed_per_rank else 0, "torch"))
            net.train()
            lr = optimizer.param_groups[0]["lr"]
            loss, parts = job.step(net, batch, step)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if scheduler is not None:
                scheduler.step()
            for k, v in parts.items():
                sums[k] = sums[k] + v if k in sums else v.clone()
            count += 1
            done = step + 1
            if done % job.log_every == 0 or done == max_steps:
                values = rank_mean(sums, count, d.world, dtype=job.log_dtype, device=d.device)
                now = time.perf_counter()
                speed = (done - tick_step) / max(now - tick, 1e-9)
                more = {} if job.log_fields is None else job.log_fields(step)
                metrics.write({"step": done, "split": "train", "lr": lr, "it_s": speed, **more, **values})
                bar.update(done, values.get("loss"), speed)
                sums, count, tick, tick_step = {}, 0, now, done
            else:
                bar.update(done)
            is_val = job.validate is not None and (done % job.val_every == 0 or done == max_steps)
            is_save = done % job.save_every == 0 or done == max_steps or is_val
            if is_val:
                improved = False
                if d.main:
                    model.eval()
                    with torch.no_grad():
                        val = job.validate(model)
                    last_val = val["loss"]
                    improved = best_val is None or last_val < best_val
                    if improved:
                        best_val = last_val
                    metrics.write({"step": done, "split": "val", **val})
                save(done, last_val, improved)
            elif is_save:
                save(done, last_val, False)
            if is_save:
                barrier(d)
        if job.save_untrained and ckpt is None and max_steps == 0:
            save(0, None, False)
            barrier(d)
    finally:
        bar.close()
        metrics.close()
    best = out / BEST
    return TrainResult(out_dir=out, steps=max(start, max_steps), last=out / LAST,
                       best=best if best.exists() else None, metrics=out / METRICS)
