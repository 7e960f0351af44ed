"""T2M-GPT training runtime (stages/training): losses, schedules, checkpoints, trainers, DDP, CLI.

Everything runs on small synthetic shard sets written here with ``stages.shards.format``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.shards.format import ShardSet, encode_sample, write_shard, write_shard_set
from stages.training.checkpoint import build_from_checkpoint, load_checkpoint
from stages.training.losses import corrupt_codes, gpt_loss, vq_loss
from stages.training.schedules import lr_factor, warmup_multistep
from stages.training.t2mgpt import (GPT_TRAIN_PRESETS, VQ_TRAIN_PRESETS, tokenize, train_gpt, train_vq,
                                    write_code_shards)

REPO = Path(__file__).resolve().parent.parent
HML_VIEW = {"view": "hml263", "version": "1",
            "tensors": {"motion": {"dtype": "float32", "shape": [None, 263]},
                        "joints": {"dtype": "float32", "shape": [None, 22, 3]}}}
CODES_VIEW = {"view": "t2m_codes", "version": "1", "tensors": {"codes": {"dtype": "int64", "shape": [None]}},
              "nb_code": 64, "frames_per_code": 4}
QUIET = {"progress": False, "tensorboard": False}


def _motion(k: int, frames: int) -> np.ndarray:
    """A smooth synthetic 263-d clip: 4 sinusoids mixed into every dim."""
    rng = np.random.default_rng(k)
    t = np.arange(frames)[:, None]
    basis = np.sin(2 * np.pi * rng.uniform(0.02, 0.08, (1, 4)) * t + rng.uniform(0, 2 * np.pi, (1, 4)))
    return (basis @ rng.normal(size=(4, 263))).astype(np.float32)


def write_hml(folder: Path, n_train: int = 8, n_val: int = 2) -> Path:
    clips = {f"c{k:02d}": _motion(k, 64 + (k % 3) * 4) for k in range(n_train + n_val)}
    clips["short"] = _motion(99, 40)  # < 64 frames: not a VQ window, still tokenised
    stacked = np.concatenate(list(clips.values()))
    mean, std = stacked.mean(0), stacked.std(0) + 1e-3
    splits: dict[str, list] = {"train": [], "val": []}
    for i, (cid, m) in enumerate(sorted(clips.items())):
        split = "val" if n_train <= i < n_train + n_val else "train"
        meta = {"length": int(m.shape[0]), "fps": 20.0, "split": split, "source": "synthetic",
                "captions": [{"text": f"a person does move number {i}", "start": 0.0, "end": 0.0}]}
        tensors = {"motion": m, "joints": np.zeros((m.shape[0], 22, 3), np.float32)}
        splits[split].append(encode_sample(cid, tensors, meta))
    write_shard_set(folder, HML_VIEW, {s: [write_shard(v, "shard-00000")] for s, v in splits.items()},
                    {"t2m_mean": mean, "t2m_std": std, "mean": mean, "std": std * 2})
    return folder


def write_codes(folder: Path, n: int = 8) -> Path:
    """Synthetic code sequences (ids < 64) with captions, one of them with a time segment."""
    rng = np.random.default_rng(7)
    splits: dict[str, list] = {"train": [], "val": []}
    for i in range(n + 2):
        split = "train" if i < n else "val"
        codes = rng.integers(0, 64, size=8 + 3 * (i % 4))
        caps = [{"text": f"clip {i} moves", "start": 0.0, "end": 0.0}]
        if i == 0:
            caps.append({"text": "the start of clip 0", "start": 0.0, "end": 1.0})  # codes 0:5
        splits[split].append(encode_sample(f"k{i:02d}", {"codes": codes},
                                           {"captions": caps, "length": len(codes), "split": split}))
    write_shard_set(folder, CODES_VIEW, {s: [write_shard(v, "shard-00000")] for s, v in splits.items()})
    return folder


def rows(metrics: Path, split: str = "train") -> list[dict]:
    return [r for r in map(json.loads, metrics.read_text().splitlines()) if r["split"] == split]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("t2mgpt")
    return {"root": root, "hml": write_hml(root / "hml"), "codes": write_codes(root / "codes")}


@pytest.fixture(scope="module")
def vq_run(data):
    """The tiny VQ-VAE trained to overfit the 8 train clips."""
    torch.set_num_threads(2)
    return train_vq(data["hml"], data["root"] / "vq", preset="tiny", max_steps=300, batch_size=8, lr=3e-3,
                    log_every=20, val_every=150, **QUIET)


# -- losses and schedules ----------------------------------------------------------------------------

def test_vq_loss_parts_and_dims():
    torch.manual_seed(0)
    gt = torch.randn(2, 8, 263)
    commit = torch.tensor(3.0)
    for dims, off_span in (("ric", (4, 67)), ("velocity", (193, 259))):
        pred = gt.clone()
        pred[..., off_span[0]:off_span[1]] += 0.5
        loss, parts = vq_loss(pred, gt, commit, aux_dims=dims)
        frac = (off_span[1] - off_span[0]) / 263
        assert parts["aux"] == pytest.approx(0.125, rel=1e-5)  # smooth L1 of 0.5 = 0.5 * 0.5**2
        assert parts["recons"] == pytest.approx(0.125 * frac, rel=1e-5)
        assert float(loss) == pytest.approx(0.125 * frac + 0.02 * 3.0 + 0.5 * 0.125, rel=1e-5)
        other = "velocity" if dims == "ric" else "ric"
        assert float(vq_loss(pred, gt, commit, aux_dims=other)[1]["aux"]) == 0.0
    with pytest.raises(ValueError, match="differ"):
        vq_loss(gt[:, :4], gt, commit)
    with pytest.raises(ValueError, match="aux_dims"):
        vq_loss(gt, gt, commit, aux_dims="root")


def test_gpt_loss_is_a_per_sample_mean_over_codes_and_end():
    torch.manual_seed(0)
    logits = torch.randn(2, 6, 5)
    target = torch.tensor([[1, 2, 4, 6, 6, 6], [0, 3, 3, 3, 4, 6]])  # End = 4, Pad = 6 (> V - 1 is fine)
    lengths = torch.tensor([2, 4])
    loss, parts = gpt_loss(logits, target, lengths)
    ce = torch.nn.functional.cross_entropy
    expect = (ce(logits[0, :3], target[0, :3]) + ce(logits[1, :5], target[1, :5])) / 2
    assert float(loss) == pytest.approx(float(expect), rel=1e-6)
    assert 0.0 <= float(parts["acc"]) <= 1.0
    with pytest.raises(ValueError, match="does not fit"):
        gpt_loss(logits, target, torch.tensor([2, 6]))


def test_corrupt_codes():
    idx = torch.arange(40).reshape(4, 10) % 7
    gen = lambda: torch.Generator().manual_seed(5)  # noqa: E731
    assert torch.equal(corrupt_codes(idx, 1.0, 64, gen()), idx)
    replaced = corrupt_codes(idx, 0.0, 64, gen())
    assert replaced.min() >= 0 and replaced.max() < 64 and not torch.equal(replaced, idx)
    half = corrupt_codes(idx, 0.5, 64, gen())
    assert torch.equal(half, corrupt_codes(idx, 0.5, 64, gen()))  # same generator state, same corruption
    assert 0 < int((half == idx).sum()) < idx.numel()
    assert corrupt_codes(idx, -1, 64, gen()).shape == idx.shape
    with pytest.raises(ValueError, match="pkeep"):
        corrupt_codes(idx, 1.5, 64, gen())


def test_schedule_values():
    # paper VQ: 1,000 warm-up steps, milestone 200,000 after them, gamma 0.05
    assert lr_factor(0, 1000, [200_000], 0.05) == pytest.approx(1 / 1001)
    assert lr_factor(999, 1000, [200_000], 0.05) == pytest.approx(1000 / 1001)
    assert lr_factor(1000, 1000, [200_000], 0.05) == 1.0
    assert lr_factor(200_999, 1000, [200_000], 0.05) == 1.0
    assert lr_factor(201_000, 1000, [200_000], 0.05) == pytest.approx(0.05)
    # paper GPT: no warm-up, milestone 150,000
    assert lr_factor(149_999, 0, [150_000], 0.05) == 1.0 and lr_factor(150_000, 0, [150_000], 0.05) == 0.05
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=2e-4)
    sched = warmup_multistep(opt, 3, [2], 0.1)
    lrs = []
    for _ in range(7):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    np.testing.assert_allclose(lrs, 2e-4 * np.array([0.25, 0.5, 0.75, 1, 1, 0.1, 0.1]), rtol=1e-9)
    assert VQ_TRAIN_PRESETS["paper"]["batch_size"] == 256 and GPT_TRAIN_PRESETS["paper"]["betas"] == (0.5, 0.9)


# -- VQ-VAE ------------------------------------------------------------------------------------------

def test_tiny_vq_overfits_and_checkpoints_load_weights_only(vq_run):
    train = rows(vq_run.metrics)
    first, last = train[0]["recons"], train[-1]["recons"]
    assert last * 10 <= first, (first, last)
    assert {"step", "loss", "recons", "commit", "aux", "perplexity", "lr", "it_s"} <= set(train[-1])
    val = rows(vq_run.metrics, "val")
    assert [r["step"] for r in val] == [150, 300] and val[0]["samples"] == 2
    raw = torch.load(vq_run.last, weights_only=True)  # plain tensors / numbers only
    assert raw["step"] == 300 and raw["kind"] == "t2mgpt-vq" and raw["preset"] == "tiny"
    assert set(raw["rng"]) == {"torch", "cuda", "numpy", "python"} and raw["stats"]["names"] == ["t2m_mean", "t2m_std"]
    assert vq_run.best is not None and load_checkpoint(vq_run.best)["val_loss"] == min(r["loss"] for r in val)
    vq = build_from_checkpoint(vq_run.last)
    assert not vq.training and vq.cfg.nb_code == 64


def test_tokenize_crops_from_frame_zero(vq_run):
    vq = build_from_checkpoint(vq_run.last)
    x = np.random.default_rng(0).normal(size=(70, 263)).astype(np.float32)
    codes = tokenize(vq, x)
    assert codes.dtype == np.int64 and codes.shape == (17,)
    assert np.array_equal(codes, vq.encode(torch.from_numpy(x[:68])[None])[0].numpy())
    with pytest.raises(ValueError, match="fewer than one code"):
        tokenize(vq, x[:3])


def _parser() -> argparse.ArgumentParser:
    from stages.cli.training import register

    parser = argparse.ArgumentParser(prog="motionpipe")
    register(parser.add_subparsers(dest="command"))
    return parser


def test_codes_command_tokenises_every_clip(vq_run, data, capsys):
    out = data["root"] / "codes_cli"
    args = _parser().parse_args(["train", "t2mgpt-codes", "--vq", str(vq_run.last), "--shards", str(data["hml"]),
                                 "--out", str(out)])
    assert args.func(args) == 0
    assert "train=9" in capsys.readouterr().out  # 8 clips + the short one
    codes = ShardSet(out)
    assert codes.manifest["dataset"]["view"] == "t2m_codes" and codes.manifest["dataset"]["nb_code"] == 64
    vq = build_from_checkpoint(vq_run.last)
    hml = ShardSet(data["hml"], "train")
    ckpt = load_checkpoint(vq_run.last)
    mean, std = ckpt["stats"]["mean"].numpy(), ckpt["stats"]["std"].numpy()
    train = ShardSet(out, "train")
    for i in range(len(hml)):
        src, got = hml.sample(i), train.sample(i)
        assert got["__key__"] == src["__key__"] and got["json"]["captions"] == src["json"]["captions"]
        assert got["json"]["length"] == len(got["codes"]) == src["motion"].shape[0] // 4
        assert np.array_equal(got["codes"], tokenize(vq, (src["motion"] - mean) / std))


def test_codes_then_tiny_gpt_overfits_and_samples_its_training_codes(vq_run, data):
    codes = write_code_shards(vq_run.last, data["hml"], data["root"] / "codes_vq")
    assert codes["samples"] == {"train": 9, "val": 2}
    result = train_gpt(data["root"] / "codes_vq", data["root"] / "gpt", preset="tiny", max_steps=200, batch_size=8,
                       lr=3e-3, pkeep=0.5, edge_drop=False, log_every=10, val_every=200, **QUIET)
    train = rows(result.metrics)
    assert train[-1]["loss"] < train[0]["loss"] / 4, (train[0]["loss"], train[-1]["loss"])
    ckpt = load_checkpoint(result.last)
    assert ckpt["text_encoder"] == {"name": "hashing", "dim": 512, "version": 1}
    gpt = build_from_checkpoint(result.last)
    from stages.training.text_encoders import make_text_encoder

    enc = make_text_encoder("hashing", dim=ckpt["text_encoder"]["dim"])
    shard = ShardSet(data["root"] / "codes_vq", "train")
    reproduced = 0
    for i in range(len(shard)):
        sample = shard.sample(i)
        got = gpt.sample(enc.encode([sample["json"]["captions"][0]["text"]]))[0].numpy()
        reproduced += np.array_equal(got, sample["codes"])
    assert reproduced >= len(shard) - 1, reproduced


# -- resume, determinism, errors ---------------------------------------------------------------------

def _losses(metrics: Path) -> list[float]:
    return [r["loss"] for r in rows(metrics)]


@pytest.mark.parametrize("kind", ["vq", "gpt"])
def test_resume_continues_the_same_curve_and_runs_are_deterministic(data, tmp_path, kind):
    def run(out, steps, resume=False):
        if kind == "vq":
            return train_vq(data["hml"], out, preset="tiny", max_steps=steps, batch_size=4, log_every=1,
                            resume=resume, **QUIET)
        return train_gpt(data["codes"], out, preset="tiny", max_steps=steps, batch_size=4, log_every=1,
                         pkeep=-1, resume=resume, **QUIET)  # dropout on, per-batch pkeep, edge drop

    full = run(tmp_path / "full", 6)
    again = run(tmp_path / "again", 6)
    assert _losses(full.metrics) == _losses(again.metrics)  # bitwise: same seed, same threads
    run(tmp_path / "split", 3)
    resumed = run(tmp_path / "split", 6, resume=True)
    assert resumed.steps == 6 and load_checkpoint(resumed.last)["step"] == 6
    np.testing.assert_allclose(_losses(resumed.metrics), _losses(full.metrics), rtol=1e-5, atol=1e-7)
    a, b = load_checkpoint(full.last)["model"], load_checkpoint(resumed.last)["model"]
    for k in a:
        if isinstance(a[k], torch.Tensor):
            torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="a checkpoint exists"):
        run(tmp_path / "split", 8)


def test_resume_refuses_a_different_recipe(data, tmp_path):
    train_vq(data["hml"], tmp_path / "r", preset="tiny", max_steps=1, batch_size=4, **QUIET)
    with pytest.raises(ValueError, match="batch_size"):
        train_vq(data["hml"], tmp_path / "r", preset="tiny", max_steps=2, batch_size=8, resume=True, **QUIET)
    with pytest.raises(ValueError, match="seed"):
        train_vq(data["hml"], tmp_path / "r", preset="tiny", max_steps=2, seed=1, resume=True, **QUIET)


def test_clear_errors(data, tmp_path):
    with pytest.raises(ValueError, match="preset"):
        train_vq(data["hml"], tmp_path / "a", preset="huge", **QUIET)
    with pytest.raises(ValueError, match="needs stats 'x_mean'"):
        train_vq(data["hml"], tmp_path / "b", stats_prefix="x", max_steps=1, **QUIET)
    with pytest.raises(ValueError, match="num_vq=512"):
        train_gpt(data["codes"], tmp_path / "c", preset="paper", max_steps=1, **QUIET)
    with pytest.raises(ValueError, match="not a code shard set"):
        train_gpt(data["hml"], tmp_path / "d", max_steps=1, **QUIET)
    with pytest.raises(ValueError, match="text-encoder-weights"):
        train_gpt(data["codes"], tmp_path / "e", text_encoder="clip", max_steps=1, **QUIET)
    args = _parser().parse_args(["train", "t2mgpt-vq", "--shards", str(tmp_path / "none"), "--out",
                                 str(tmp_path / "f"), "--no-progress"])
    assert args.func(args) == 2


def test_tensorboard_when_importable_and_progress_bar(data, tmp_path, monkeypatch):
    """TensorBoard is optional: a stand-in ``torch.utils.tensorboard`` receives the scalars."""
    import types

    logged: list[tuple[str, float, int]] = []

    class Writer:
        def __init__(self, folder):
            self.folder = folder

        def add_scalar(self, tag, value, step):
            logged.append((tag, value, step))

        def close(self):
            logged.append(("closed", 0.0, 0))

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", types.SimpleNamespace(SummaryWriter=Writer))
    train_vq(data["hml"], tmp_path / "tb", preset="tiny", max_steps=2, batch_size=4, log_every=1, progress=True)
    assert ("closed", 0.0, 0) in logged
    assert {(tag, step) for tag, _, step in logged if tag == "train/recons"} == {("train/recons", 1), ("train/recons", 2)}
    assert any(tag == "val/loss" for tag, _, _ in logged)


def test_gpt_segments_become_items(data):
    from stages.training.t2mgpt import _load_code_items

    texts: dict[str, int] = {}
    items = _load_code_items(data["codes"], "train", texts, 4)
    assert len(items.codes) == 9  # 8 clips + the 1-second segment of clip 0 (20 fps / 4 = 5 codes)
    seg = [i for i, c in enumerate(items.captions) if texts["the start of clip 0"] in c]
    full = ShardSet(data["codes"], "train").sample(0)["codes"]
    assert np.array_equal(items.codes[seg[0]], full[:5])


# -- distributed -------------------------------------------------------------------------------------

_WORKER = """
import sys
import torch
torch.set_num_threads(1)
sys.path.insert(0, {repo!r})
from stages.training.t2mgpt import train_gpt, train_vq
hml, codes, out = sys.argv[1:4]
quiet = dict(progress=False, tensorboard=False, log_every=1)
train_vq(hml, out + "/vq", preset="tiny", max_steps=4, batch_size=8, **quiet)
train_gpt(codes, out + "/gpt", preset="tiny", max_steps=4, batch_size=8, pkeep=0.5,
          model_overrides={{"drop_out_rate": 0.0}}, **quiet)
"""


def test_ddp_two_gloo_processes_equal_one_process(data, tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(_WORKER.format(repo=str(REPO)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for k in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", str(script),
           str(data["hml"]), str(data["codes"]), str(tmp_path / "ddp")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    quiet = {"log_every": 1, **QUIET}
    vq = train_vq(data["hml"], tmp_path / "one_vq", preset="tiny", max_steps=4, batch_size=8, **quiet)
    gpt = train_gpt(data["codes"], tmp_path / "one_gpt", preset="tiny", max_steps=4, batch_size=8, pkeep=0.5,
                    model_overrides={"drop_out_rate": 0.0}, **quiet)
    for name, single in (("vq", vq), ("gpt", gpt)):
        ddp = tmp_path / "ddp" / name
        assert json.loads((ddp / "run.json").read_text())["world_size"] == 2
        assert len(_losses(ddp / "metrics.jsonl")) == 4
        np.testing.assert_allclose(_losses(ddp / "metrics.jsonl"), _losses(single.metrics), rtol=1e-5)
    # the quantizer's EMA saw the whole global batch: same code usage as one process
    ppl = [[r["perplexity"] for r in rows(m)] for m in (tmp_path / "ddp" / "vq" / "metrics.jsonl", vq.metrics)]
    np.testing.assert_allclose(*ppl, rtol=0.02)
