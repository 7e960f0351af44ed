"""UM-CVAE (stages/models/umcvae.py) and its trainer / sampler (stages/training/umcvae.py).

Synthetic ``actor`` shard sets are written here; everything runs on CPU with the ``tiny`` preset,
except the ``paper`` shape and parameter checks, which run on torch's ``meta`` device.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.geometry.kinematics import forward_kinematics
from stages.geometry.rotations import Rot6D, SixDConvention, UntaggedSixDError, axis_angle_to_matrix
from stages.models.umcvae import (PAPER_GATING, PAPER_TRAINABLE, PAPER_TRAINABLE_UESTC, actor_joints,
                                  build_umcvae, default_skeleton, from_actor_output, parameter_counts,
                                  released_state_dict, rot6d_rows_to_matrix, to_actor_input)
from stages.shards.format import encode_sample, write_shard, write_shard_set
from stages.training.umcvae import (bank_rows, load_umcvae_checkpoint, model_from_checkpoint, sample_umcvae,
                                    train_umcvae, umcvae_loss)

REPO = Path(__file__).resolve().parent.parent
ACTOR_VIEW = {"view": "actor", "version": "1",
              "tensors": {"rot6d": {"dtype": "float32", "shape": [None, 24, 6]},
                          "translation": {"dtype": "float32", "shape": [None, 3]}}}
QUIET = {"progress": False}


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _rotations(k: int, frames: int, label: int) -> np.ndarray:
    """(T, 24, 3, 3) smooth rotations whose frequency depends on the label."""
    rng = np.random.default_rng(k)
    t = np.arange(frames)[:, None, None]
    amp = rng.uniform(0.1, 0.4, (1, 24, 3))
    aa = amp * np.sin(2 * np.pi * (0.03 + 0.02 * label) * t + rng.uniform(0, 2 * np.pi, (1, 24, 3)))
    return axis_angle_to_matrix(aa)


def write_actor(folder: Path, per_class: int = 4, classes: int = 2, frames=(20, 14)) -> Path:
    samples = []
    for c in range(classes):
        for i in range(per_class):
            k = c * per_class + i
            T = frames[k % len(frames)]
            R = _rotations(k, T, c)
            six = np.asarray(Rot6D.from_matrix(R, SixDConvention.ROWS).data, np.float32)
            trans = (np.linspace(0, 0.5, T)[:, None] * np.array([1.0, 0.0, 0.5 * c])).astype(np.float32)
            meta = {"length": T, "y": c, "label_space": "synthetic", "split": "train", "rot6d": "rows (test)"}
            samples.append((f"clip{k:03d}", {"rot6d": six, "translation": trans}, meta))
    encoded = [encode_sample(cid, t, m) for cid, t, m in sorted(samples, key=lambda s: s[0])]
    write_shard_set(folder, ACTOR_VIEW, {"train": [write_shard(encoded, "shard-00000")]})
    return folder


@pytest.fixture(scope="module")
def actor_shards(tmp_path_factory) -> Path:
    return write_actor(tmp_path_factory.mktemp("actor") / "shards")


# -- model: shapes and parameters --------------------------------------------------------------------

def test_shapes_through_every_block():
    torch.manual_seed(0)
    model, cfg = build_umcvae("tiny", num_classes=3)
    B, T = 3, cfg.num_frames
    x, y = torch.randn(B, cfg.rows, 6, T), torch.tensor([0, 1, 2])
    enc = model.encoder
    h = x.reshape(B, cfg.content_dim, T)
    sizes = []
    for i, layer in enumerate(enc.tcn_layers_for_content):
        h = layer(h)
        sizes.append(h.shape[-1])
    assert sizes == [8, 4, 2, 1, 1, 1] and h.shape == (B, cfg.content_dim, 1)
    assert enc.content(x).shape == (B, cfg.content_dim)
    g = torch.cat([x.permute(0, 2, 3, 1), torch.zeros(B, 6, T, 1)], dim=3)
    widths = []
    for layer in enc.feats_embedding:
        w = layer.gcn.gate(g)
        assert w.shape == (B, cfg.num_experts) and torch.allclose(w.sum(1), torch.ones(B))
        assert layer.gcn(g).shape == g.shape
        g = layer(g)
        widths.append(g.shape[1])
        assert g.shape[2:] == (T, cfg.nodes)
    assert widths == [*cfg.gcn_channels, 6]
    gamma, beta = enc.film(x, y)
    assert gamma.shape == beta.shape == (B, cfg.latent_dim)
    out = model(x, y)
    assert out["mu"].shape == out["logvar"].shape == out["z"].shape == (B, cfg.latent_dim)
    assert out["output"].shape == x.shape
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[0, 10:] = False
    dec = model.decode(out["z"], gamma, beta, mask)
    assert torch.all(dec[0, :, :, 10:] == 0) and torch.any(dec[0, :, :, :10] != 0)
    with pytest.raises(ValueError, match="must be"):
        model(torch.randn(B, cfg.rows, 6, T + 1), y)


def test_decoder_ignores_the_label():
    model, cfg = build_umcvae("tiny", num_classes=3)
    model.eval()
    z, g, b = torch.randn(2, cfg.latent_dim), torch.randn(2, cfg.latent_dim), torch.randn(2, cfg.latent_dim)
    with torch.no_grad():
        before = model.decode(z, g, b)
        model.encoder.label_embedding.add_(1.0)
        model.decoder.actionBiases.add_(1.0)
        assert torch.equal(before, model.decode(z, g, b))


def test_paper_parameter_counts_and_released_layout():
    with torch.device("meta"):
        model, cfg = build_umcvae("paper")
        counts = parameter_counts(model)
        assert counts["trainable"] == PAPER_TRAINABLE == 175_806_123
        assert counts["gating"] == PAPER_GATING == 166_402_064
        uestc, _ = build_umcvae("paper", num_classes=40)
        assert parameter_counts(uestc)["trainable"] == PAPER_TRAINABLE_UESTC == 175_813_459
        out = model(torch.randn(2, 25, 6, 64), torch.tensor([0, 11]))
    assert out["output"].shape == (2, 25, 6, 64) and out["gamma"].shape == (2, 256)
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    # names and shapes of the released gcntcnfilmin.py
    assert shapes["encoder.feats_embedding.2.gcn.gating_layer0.weight"] == (256, 256 * 64 * 26)
    assert shapes["encoder.feats_embedding.0.gcn.A"] == (4, 64, 26, 26)
    assert shapes["encoder.feats_embedding.1.tcn.0.weight"] == (256, 64, 1, 1)
    assert shapes["encoder.feats_embedding.3.residual.1.running_var"] == (6,)
    assert shapes["encoder.tcn_layers_for_content.0.0.weight"] == (150, 150, 15)
    assert shapes["encoder.tcn_layers_for_content.3.0.weight"] == (150, 150, 7)
    assert shapes["encoder.tcn_layers_for_label.1.0.weight"] == (156, 156, 15)
    assert shapes["encoder.modulation.weight"] == (512, 156 * 64)
    assert shapes["encoder.label_embedding"] == (12, 6) and shapes["decoder.actionBiases"] == (12, 256)
    assert shapes["decoder.sequence_pos_encoder.pe"] == (5000, 1, 256)
    assert shapes["decoder.gru.weight_hh_l3"] == (768, 256) and shapes["decoder.final_layer.weight"] == (150, 256)


def test_released_state_dict_loads_strictly():
    model, _ = build_umcvae("tiny", num_classes=2)
    other, _ = build_umcvae("tiny", num_classes=2)
    released = {"rotation2xyz.smpl_model.shapedirs": torch.zeros(3), **other.state_dict()}
    model.load_state_dict(released_state_dict({"model": released}), strict=True)
    assert torch.equal(model.encoder.modulation.weight, other.encoder.modulation.weight)


def test_gating_dropout_modes():
    torch.manual_seed(1)
    x = torch.randn(2, 25, 6, 16)
    y = torch.tensor([0, 1])
    for mode, stochastic in (("train", False), ("released", True)):
        torch.manual_seed(2)
        model, _ = build_umcvae("tiny", num_classes=2, gating_dropout_mode=mode)
        model.eval()
        with torch.no_grad():
            a, b = model.encoder.film(x, y), model.encoder.film(x, y)
        assert (not torch.equal(a[0], b[0])) == stochastic, mode
    with pytest.raises(ValueError, match="gating_dropout_mode"):
        build_umcvae("tiny", gating_dropout_mode="always")


# -- 6D conventions and FK at the boundary ------------------------------------------------------------

def test_actor_input_converts_tagged_6d_and_refuses_bare_arrays():
    R = _rotations(3, 5, 0)
    trans = np.random.default_rng(0).normal(size=(5, 3))
    rows = to_actor_input(Rot6D.from_matrix(R, SixDConvention.ROWS), trans)
    cols = to_actor_input(Rot6D.from_matrix(R, SixDConvention.INTERLEAVED_COLUMNS), trans)
    assert rows.shape == (25, 6, 5) and np.allclose(rows, cols, atol=1e-6)
    assert np.allclose(rows[0, :, 2], R[2, 0, :2].reshape(6), atol=1e-6)  # first two ROWS
    assert np.allclose(rows[24, :3].T, trans) and np.all(rows[24, 3:] == 0)
    with pytest.raises(UntaggedSixDError):
        to_actor_input(np.zeros((5, 24, 6)), trans)
    rot6d, t_back = from_actor_output(rows)
    assert rot6d.convention is SixDConvention.ROWS and np.allclose(rot6d.to_matrix(), R, atol=1e-5)
    assert np.allclose(t_back, trans, atol=1e-6)


def test_torch_row_6d_and_fk_match_the_schemas():
    R = _rotations(4, 6, 1)
    six = np.asarray(Rot6D.from_matrix(R, SixDConvention.ROWS).data) + 0.05  # not orthonormal
    ref = Rot6D(six, SixDConvention.ROWS).to_matrix()
    assert np.allclose(rot6d_rows_to_matrix(torch.from_numpy(six)).numpy(), ref, atol=1e-10)
    trans = np.random.default_rng(1).normal(size=(6, 3))
    x = torch.from_numpy(to_actor_input(Rot6D.from_matrix(R, SixDConvention.ROWS), trans)).double()[None]
    skel = default_skeleton()
    off = skel.offsets.copy()
    off[0] = 0
    for vertstrans in (False, True):
        want = forward_kinematics(R, off, skel.parents, root_translation=trans if vertstrans else None)
        got = actor_joints(x, skel, vertstrans)[0].numpy()
        assert np.allclose(got, want, atol=1e-5), vertstrans


def test_kl_is_summed():
    torch.manual_seed(0)
    out = {"mu": torch.randn(4, 8), "logvar": torch.randn(4, 8)}
    x = torch.randn(4, 25, 6, 16)
    out["output"] = x.clone()
    _, parts = umcvae_loss(out, x, default_skeleton(), lambda_kl=1e-5)
    want = -0.5 * (1 + out["logvar"] - out["mu"] ** 2 - out["logvar"].exp()).sum()
    assert torch.isclose(parts["kl"], want) and parts["rc"] == 0 and parts["rcxyz"] < 1e-10


# -- training, bank, sampling -------------------------------------------------------------------------

def _losses(metrics: Path) -> list[float]:
    return [json.loads(line)["loss"] for line in metrics.read_text().splitlines()]


def test_tiny_overfits_a_few_clips(tmp_path):
    shards = write_actor(tmp_path / "four", per_class=2, classes=2, frames=(16,))
    res = train_umcvae(shards, tmp_path / "run", preset="tiny", max_steps=100, batch_size=4, seed=0,
                       lambda_kl=1e-5, log_every=10, **QUIET)
    losses = _losses(res.metrics)  # means over steps 1-10, ..., 91-100
    assert len(losses) == 10 and losses[0] / losses[-1] >= 10, losses


def test_resume_equals_uninterrupted(actor_shards, tmp_path):
    kw = dict(preset="tiny", batch_size=4, seed=3, log_every=1, save_every=3, **QUIET)
    full = train_umcvae(actor_shards, tmp_path / "full", max_steps=6, **kw)
    train_umcvae(actor_shards, tmp_path / "part", max_steps=3, **kw)
    with pytest.raises(ValueError, match="resume"):
        train_umcvae(actor_shards, tmp_path / "part", max_steps=6, **kw)
    part = train_umcvae(actor_shards, tmp_path / "part", max_steps=6, resume=True, **kw)
    a, b = load_umcvae_checkpoint(full.last), load_umcvae_checkpoint(part.last)
    assert a["step"] == b["step"] == 6
    for k, v in a["model"].items():
        assert torch.allclose(v.float(), b["model"][k].float(), atol=1e-6), k
    assert np.allclose(_losses(full.metrics), _losses(part.metrics), rtol=1e-6)


def test_film_bank_per_class_and_interpolation(actor_shards, tmp_path):
    res = train_umcvae(actor_shards, tmp_path / "bank", preset="tiny", max_steps=2, batch_size=4, seed=1,
                       bank_size=3, **QUIET)
    ckpt = load_umcvae_checkpoint(res.last)
    bank = ckpt["bank"]
    assert bank["labels"].tolist() == [0, 0, 0, 1, 1, 1]
    assert bank["keys"] == ["clip000", "clip001", "clip002", "clip004", "clip005", "clip006"]
    assert bank["gamma"].shape == bank["beta"].shape == (6, 32)
    # the bank row is the model's FiLM output on the centre-cropped clip of that class
    from stages.training.umcvae import ActorClips

    clips = ActorClips(actor_shards, 16, seed=1)
    model = model_from_checkpoint(ckpt)
    i = clips.keys.index("clip005")
    with torch.no_grad():
        g, b = model.encoder.film(torch.from_numpy(clips.centred(i))[None], torch.tensor([1]))
    assert torch.allclose(g[0], bank["gamma"][4], atol=1e-5) and torch.allclose(b[0], bank["beta"][4], atol=1e-5)
    assert list(bank_rows(bank, 1)) == [3, 4, 5]
    with pytest.raises(ValueError, match="no row of class 7"):
        sample_umcvae(res.last, 7)
    row = sample_umcvae(res.last, 1, row=2, seed=5, num=2)
    mixed = sample_umcvae(res.last, 1, interpolate=(2, 0), weights=(1.0, 0.0), seed=5, num=2)
    other = sample_umcvae(res.last, 1, interpolate=(0, 2), weights=(1.0, 0.0), seed=5, num=2)
    assert row.shape == (2, 25, 6, 16) and row.dtype == np.float32
    assert np.allclose(row, mixed, atol=1e-6) and not np.allclose(row, other, atol=1e-4)
    half = sample_umcvae(res.last, 1, interpolate=(0, 2), seed=5, num=2)
    assert not np.allclose(half, row, atol=1e-4)
    out, joints = sample_umcvae(res.last, 0, seed=1, num=3, with_joints=True)
    assert out.shape == (3, 25, 6, 16) and joints.shape == (3, 16, 24, 3)
    assert np.all(np.isfinite(joints))
    assert np.allclose(joints[:, :, 0], out[:, 24, :3].transpose(0, 2, 1), atol=1e-5)  # root = translation row


# -- DDP -------------------------------------------------------------------------------------------------

# every dropout off, so that the masks (drawn per rank) cannot differ from one process's
_NO_DROPOUT = {"gcn_dropout": 0.0, "gating_dropout": 0.0, "film_dropout": 0.0, "pe_dropout": 0.0}
_DDP_RUN = dict(preset="tiny", max_steps=4, batch_size=4, seed=5, log_every=1, bank_size=2,
                model_overrides=_NO_DROPOUT, **QUIET)
_WORKER = """
import sys
sys.path.insert(0, {repo!r})
import torch
torch.set_num_threads(1)
from stages.training.umcvae import train_umcvae
train_umcvae(sys.argv[1], sys.argv[2], **{kw!r})
"""


def test_ddp_two_gloo_processes_equal_one_process(actor_shards, tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(_WORKER.format(repo=str(REPO), kw=_DDP_RUN))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for k in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", str(script),
           str(actor_shards), str(tmp_path / "ddp")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    single = train_umcvae(actor_shards, tmp_path / "one", **_DDP_RUN)
    ddp = tmp_path / "ddp"
    assert json.loads((ddp / "run.json").read_text())["world_size"] == 2
    assert len(_losses(ddp / "metrics.jsonl")) == 4  # rank 0 alone writes
    curves = [[[json.loads(ln)[k] for ln in (m / "metrics.jsonl").read_text().splitlines()]
               for k in ("loss", "rc", "rcxyz", "kl")] for m in (ddp, single.out_dir)]
    np.testing.assert_allclose(curves[0][0], curves[1][0], rtol=1e-5)
    np.testing.assert_allclose(curves[0][1:], curves[1][1:], rtol=1e-4)  # kl: the sum over the global batch
    a, b = load_umcvae_checkpoint(ddp / "last.pt"), load_umcvae_checkpoint(single.last)
    assert a["world_size"] == 2 and a["step"] == b["step"] == 4
    # weights and BatchNorm running statistics (global-batch statistics) follow one process's; the conv
    # biases in front of a BatchNorm have no true gradient, so Adam turns float noise into lr-sized
    # steps there (and into the running means that absorb them)
    for k, v in b["model"].items():
        loose = k.endswith(("tcn.0.bias", "residual.0.bias", "running_mean"))
        assert torch.allclose(a["model"][k].double(), v.double(), atol=2e-2 if loose else 1e-3), k
    # rank 0's bank is the final model's (eval mode, centre crops)
    from stages.training.umcvae import ActorClips, film_bank

    bank = film_bank(model_from_checkpoint(a), ActorClips(actor_shards, 16, seed=5), per_class=2, seed=5)
    assert a["bank"]["keys"] == bank["keys"] == b["bank"]["keys"] == ["clip000", "clip001", "clip004", "clip005"]
    for k in ("gamma", "beta"):
        assert torch.allclose(a["bank"][k], bank[k], atol=1e-6), k
