"""DSAG model, losses, training and sampling (stages/models/dsag.py, stages/training/dsag.py).

Numbers: models_dsag_umcvae.md §2 and the task brief (3,559,385 trainable, 88,401 unused)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from stages.geometry.kinematics import forward_kinematics, offsets_from_joints
from stages.geometry.rotations import Rot6D, SixDConvention, axis_angle_to_matrix
from schemas.skeletons import get_skeleton
from stages.models import dsag as M
from stages.training import dsag as TD

PARENTS = get_skeleton("dsag52").parents


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _rest(rng):
    rest = np.zeros((52, 3))
    for j, p in enumerate(PARENTS):
        if p >= 0:
            rest[j] = rest[p] + rng.normal(0, 0.1, 3)
    return rest


def _clip(rng, n_real=48, T=64, label=0):
    rest = np.stack([_rest(rng), _rest(rng)]).astype(np.float32)
    t = np.linspace(0, 1, T)[:, None, None, None]
    aa = rng.normal(0, 0.4, (1, 2, 52, 3)) * np.sin(2 * np.pi * t + rng.uniform(0, 6, (1, 2, 52, 1)))
    R = axis_angle_to_matrix(aa)
    x = forward_kinematics(R, offsets_from_joints(rest, PARENTS)[None], PARENTS).astype(np.float32)
    r6 = Rot6D.from_matrix(R, SixDConvention.INTERLEAVED_COLUMNS).data.astype(np.float32)
    root = np.concatenate([np.cumsum(rng.normal(0, .01, (T, 3)), 0), np.full((T, 3), 1.0)], 1).astype(np.float32)
    mask = np.zeros((T, 2), bool)
    mask[:n_real] = True
    x[n_real:], r6[n_real:], root[n_real:] = x[n_real - 1], r6[n_real - 1], root[n_real - 1]
    from stages.xpose.selection import length_code

    wrists = np.concatenate([x[:, :, 21], x[:, :, 20]], 1).reshape(T, 12)
    return {"x": x, "rot6d": r6, "mean_pose": rest, "root_residual": root, "wrists": wrists.astype(np.float32),
            "length_code": length_code(n_real, T), "mask": mask}, label


def _write_shards(folder, n=4, seed=0):
    from stages.shards.format import encode_sample, write_shard, write_shard_set

    rng = np.random.default_rng(seed)
    space = {"dataset": "ntu", "class_list": "released94", "space": "position0", "num_classes": 94}
    samples = []
    for i in range(n):
        tensors, _ = _clip(rng, n_real=40 + 6 * i, label=i)
        meta = {"y": [0, 23, 1, 25][i % 4], "label_space": space, "length": 64, "window": 64, "split": "train"}
        samples.append(encode_sample(f"clip{i:03d}", tensors, meta))
    view = {"view": "dsag", "version": "1", "description": "synthetic DSAG clips",
            "tensors": {k: {"dtype": "bool" if k == "mask" else "float32", "shape": s} for k, s in {
                "x": [None, 2, 52, 3], "rot6d": [None, 2, 52, 6], "mean_pose": [2, 52, 3],
                "root_residual": [None, 6], "wrists": [None, 12], "length_code": [None, 1], "mask": [None, 2]}.items()}}
    write_shard_set(folder, view, {"train": [write_shard(samples, "shard-00000")]})
    return folder


def _inputs(cfg, n=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    P, T = cfg.persons, cfg.frames
    return (torch.randn(n, T, P * 22 * 6, generator=g), torch.randn(n, T, P * 30 * 6, generator=g),
            torch.eye(cfg.num_classes)[:n], torch.randn(n, 6, generator=g), torch.randn(n, T, 3 * P, generator=g),
            torch.rand(n, T, 1, generator=g), torch.randn(n, T, 6 * P, generator=g))


# -- architecture ----------------------------------------------------------------------------------------

def test_paper_parameter_counts_match_the_released_model():
    with torch.device("meta"):
        m = M.build_dsag("paper")
    counts = M.parameter_counts(m)
    assert counts == {"trainable": M.RELEASED_TRAINABLE, "frozen": 120, "unused": M.RELEASED_UNUSED}
    assert (M.RELEASED_TRAINABLE, M.RELEASED_UNUSED) == (3_559_385, 88_401)
    sd = {k: tuple(v.shape) for k, v in m.state_dict().items()}
    # released names and shapes (model.py)
    assert sd["z_pre"] == (1, 240, 768) and sd["pi"] == (120,)
    assert sd["hidden2latent.weight"] == (1536, 928) and sd["latent2hidden.weight"] == (768, 894)
    assert sd["encoder_attn1.w_q.weight"] == (168, 168) and sd["encoder_attn2_hand.w_q.weight"] == (111, 112)
    assert sd["decoder1.weight"] == (264, 168) and sd["decoder_hand1.weight"] == (360, 232)
    assert sd["encode_s1.conv1.weight"] == (42, 42, 3, 1) and sd["decode_s2_hand.conv1.weight"] == (58, 58, 3, 1)
    assert sd["root5.weight"] == (6, 80) and sd["wrist_encoder4.weight"] == (10, 48)
    assert sd["r_encoder4.weight"] == (20, 24) and sd["seq_decoder1.weight"] == (4, 768)
    assert "encoder1.shortcut.bn.running_mean" in sd


def test_unused_parameters_get_no_gradient_and_block_shapes():
    m = M.build_dsag("tiny")
    cfg = m.cfg
    body, hand = _inputs(cfg)[:2]
    assert m.encode_body(body).shape == (2, 4, 80)
    assert m.encode_hand(hand).shape == (2, 4, 112)
    assert m.decode_body(torch.randn(2, 4, 80)).shape == (2, 64, 264)
    assert m.decode_hand(torch.randn(2, 4, 112)).shape == (2, 64, 360)
    assert m.encode_root(torch.randn(2, 64, 6)).shape == (2, 20)
    assert m.encode_wrists(torch.randn(2, 64, 12)).shape == (2, 10)
    assert m.encode_length(torch.rand(2, 64, 1)).shape == (2, 4)
    assert m.decode_root(torch.randn(2, 320)).shape == (2, 64, 6)
    assert m.decode_length(torch.randn(2, 768)).shape == (2, 64, 1)
    out = m(*_inputs(cfg))
    shapes = {k: tuple(v.shape) for k, v in out.items()}
    assert shapes == {"body6d": (2, 64, 2, 22, 6), "hand6d": (2, 64, 2, 30, 6), "root": (2, 64, 6),
                      "length_code": (2, 64, 1), "kl": (), "z": (2, cfg.latent_dim)}
    sum(v.sum() for k, v in out.items() if k != "z").backward()
    no_grad = sum(p.numel() for p in m.parameters() if p.requires_grad and p.grad is None)
    assert no_grad == M.parameter_counts(m)["unused"] > 0


def test_attention_is_causal():
    att = M._modules()["TemporalAttention"](12, 3)
    with torch.no_grad():
        att.gamma.fill_(1.0)
    x = torch.randn(1, 5, 12)
    y = x.clone()
    y[:, 3:] += 1.0
    assert torch.allclose(att(x)[:, :3], att(y)[:, :3]) and not torch.allclose(att(x)[:, 3:], att(y)[:, 3:])


# -- KL, length code, 6D, FK -----------------------------------------------------------------------------

def test_gmm_kl_matches_monte_carlo():
    torch.manual_seed(0)
    D = 3
    mean, var = torch.tensor([[0.3, -0.2, 0.5]]), torch.tensor([[0.5, 1.5, 0.8]])
    pm, pv = torch.zeros(1, 1, D), torch.ones(1, 1, D)
    z = mean + var.sqrt() * torch.randn(200_000, D, dtype=torch.float64)
    mc = (M.log_normal(z, mean, var) - M.log_normal_mixture(z, pm, pv)).mean()
    exact = 0.5 * (var + mean ** 2 - 1 - var.log()).sum()
    assert abs(float(mc - exact)) < 0.01
    # a two-component mixture against an independent numpy estimate of log p(z)
    pm2, pv2 = torch.tensor([[[1.0, 0, 0], [-1.0, 0.5, 0]]]), torch.tensor([[[0.5, 1, 1], [1.0, 2, 0.5]]])
    zn, m2, v2 = z.numpy(), pm2[0].numpy(), pv2[0].numpy()
    comp = -0.5 * (np.log(2 * np.pi * v2).sum(-1) + ((zn[:, None] - m2) ** 2 / v2).sum(-1))
    log_p = np.logaddexp(comp[:, 0], comp[:, 1]) - np.log(2)
    log_q = -0.5 * (np.log(2 * np.pi * var.numpy()).sum() + ((zn - mean.numpy()) ** 2 / var.numpy()).sum(-1))
    assert abs(float((M.log_normal(z, mean, var) - M.log_normal_mixture(z, pm2, pv2)).mean())
               - (log_q - log_p).mean()) < 1e-6


def test_length_code_round_trip():
    from stages.xpose.selection import length_code

    # steps with t / L <= 0.975: L itself up to float32 rounding at t = 0.975 L (t = 39 for L = 40)
    got = [int(M.length_from_code(length_code(n, 64))) for n in (1, 17, 40, 63, 64)]
    assert got == [1, 17, 39, 62, 62]  # 64 real frames: L = 63, the released off-by-one (§2.1)
    assert list(M.length_from_code(np.stack([length_code(20, 64), length_code(50, 64)]))) == [20, 49]
    r = np.zeros((1, 64, 6), np.float32)
    r[0, :30, 0] = np.arange(30)
    assert int(TD.root_mask(torch.from_numpy(r)).sum()) == 30  # first zero frame = L


def test_6d_boundary_conversion_and_fk():
    rng = np.random.default_rng(1)
    R = axis_angle_to_matrix(rng.normal(0, 1, (5, 52, 3)))
    rows = Rot6D.from_matrix(R, SixDConvention.ROWS)
    inter = M.to_model_rot6d(rows)
    assert np.allclose(inter, R[..., :, :2].reshape(5, 52, 6), atol=1e-6)
    assert not np.allclose(inter, rows.data, atol=1e-3)
    assert M.from_model_rot6d(inter).convention is SixDConvention.INTERLEAVED_COLUMNS
    from stages.geometry.rotations import UntaggedSixDError

    with pytest.raises(UntaggedSixDError):
        M.to_model_rot6d(inter)
    Rt = M.rot6d_to_matrix_torch(torch.from_numpy(inter).double())
    assert np.allclose(Rt.numpy(), R, atol=1e-6)
    rest = _rest(rng)
    ours = M.fk_torch(Rt, torch.from_numpy(rest), PARENTS).numpy()
    assert np.allclose(ours, forward_kinematics(Rt.numpy(), offsets_from_joints(rest, PARENTS), PARENTS), atol=1e-9)


# -- training and sampling -------------------------------------------------------------------------------

def test_tiny_overfits_resumes_and_samples(tmp_path):
    shards = _write_shards(tmp_path / "shards", n=2)
    res = TD.train_dsag(shards, tmp_path / "run", preset="tiny", max_steps=80, batch_size=2, seed=3,
                        progress=False, lr=1e-2, log_every=1)
    lines = [json.loads(s) for s in res.metrics.read_text().splitlines()]
    assert len(lines) == 80 and lines[-1]["loss"] * 10 <= lines[0]["loss"], (lines[0]["loss"], lines[-1]["loss"])
    assert lines[-1]["leg6d"] > 0 and lines[-1]["kl_weight"] == pytest.approx(0.1)
    # resume: 6 + 6 steps == 12 steps (cyclic KL, so the weight changes on the way)
    kw = {"preset": "tiny", "batch_size": 2, "seed": 5, "progress": False, "kl": "cyclic"}
    full = TD.train_dsag(shards, tmp_path / "full", max_steps=12, **kw)
    TD.train_dsag(shards, tmp_path / "half", max_steps=6, **kw)
    TD.train_dsag(shards, tmp_path / "half", max_steps=12, resume=True, **kw)
    a = TD.load_dsag_checkpoint(full.last)["model"]
    b = TD.load_dsag_checkpoint(tmp_path / "half" / "last.pt")["model"]
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-5) for k in a)
    with pytest.raises(ValueError, match="checkpoint exists"):
        TD.train_dsag(shards, tmp_path / "half", max_steps=12, **kw)
    out = TD.sample_dsag(res.last, 23, seed=1, num=2)
    assert out["joints"].shape == (2, 64, 2, 52, 3) and out["rot6d"].shape == (2, 64, 2, 52, 6)
    assert out["length"].shape == (2,) and np.all((1 <= out["length"]) & (out["length"] <= 64))
    assert np.allclose(out["joints"][:, :, 0, 0], out["joints_local"][:, :, 0, 0] + out["root"][..., :3], atol=1e-5)
    assert np.array_equal(out["joints"], TD.sample_dsag(res.last, 23, seed=1, num=2)["joints"])
    assert TD.sample_dsag(res.last, 23, persons=1)["joints"].shape == (1, 64, 1, 52, 3)


def test_schedules():
    assert TD.lr_factor(0, 10, 20, 0.5, 170) == 1.0
    assert TD.lr_factor(200, 10, 20, 0.5, 170) == 0.5
    assert TD.lr_factor(10 ** 6, 10, 20, 0.5, 170) == 0.5 ** 8  # final lr 1.5e-2 / 256 = 5.9e-5
    w = [TD.kl_weight(s, 100, "cyclic") for s in range(100)]
    assert w[0] == 0 and max(w) == pytest.approx(0.1) and w[19] == pytest.approx(0.1) and w[20] == 0
    assert TD.kl_weight(7, 100, "constant") == 0.1
    with pytest.raises(ValueError):
        TD.kl_weight(0, 1, "linear")
    assert TD.leg_class_indices({"dataset": "ntu", "class_list": "released94", "space": "position0"}) == (
        23, 25, 87, 88, 90)


# -- distributed -----------------------------------------------------------------------------------------

_DDP_WORKER = """
import sys
import torch
torch.set_num_threads(1)
sys.path.insert(0, {repo!r})
from stages.training.dsag import train_dsag
shards, out = sys.argv[1:3]
train_dsag(shards, out, preset="tiny", max_steps=4, batch_size=4, seed=7, progress=False, log_every=1)
"""


def test_ddp_two_gloo_processes_equal_one_process(tmp_path):
    """2 gloo ranks x 2 clips == 1 process x 4 clips: the BatchNorms see the global batch, the masked
    L1s divide by the global mask count, the reparameterisation noise is the global draw's rows.

    Exact (float32 rounding) at step 1; later steps drift: Adam's first update is lr * g / (|g| + 1e-8),
    so parameter elements whose gradient is within rounding noise of 0 (e.g. conv biases in front of a
    BatchNorm, true gradient 0) move by a random +-lr, differently in 1 and 2 processes. Measured (seeds
    7, 11): step 1 <= 6e-7 relative on every part, step 2 loss <= 3.2e-6, steps 3-4 loss <= 1.4e-3.
    Before global BatchNorm/masks/noise the step-1 loss was 6.3e-3 off."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    shards = _write_shards(tmp_path / "shards", n=4)
    script = tmp_path / "worker.py"
    script.write_text(_DDP_WORKER.format(repo=str(repo)))
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR",
                                                             "MASTER_PORT")}
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", str(script),
           str(shards), str(tmp_path / "ddp")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=repo, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    one = TD.train_dsag(shards, tmp_path / "one", preset="tiny", max_steps=4, batch_size=4, seed=7,
                        progress=False, log_every=1)
    ddp = tmp_path / "ddp"
    assert json.loads((ddp / "run.json").read_text())["world_size"] == 2
    two, single = ([json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()] for d in (ddp, one.out_dir))
    assert len(two) == len(single) == 4
    parts = ("loss", "l3d_body", "l3d_hand", "l6d_body", "l6d_hand", "leg6d", "root", "length", "kl")
    for key in parts:  # step 1: same init, same global batch, same noise
        assert two[0][key] == pytest.approx(single[0][key], rel=1e-5, abs=1e-9), key
    assert two[1]["loss"] == pytest.approx(single[1]["loss"], rel=1e-4)  # after one global-batch update
    np.testing.assert_allclose([r["loss"] for r in two], [r["loss"] for r in single], rtol=5e-3)
    assert single[-1]["loss"] < single[0]["loss"]  # it trained
    a = TD.load_dsag_checkpoint(ddp / "last.pt")["model"]
    b = TD.load_dsag_checkpoint(one.last)["model"]
    tracked = [k for k in a if k.endswith("num_batches_tracked")]
    assert all(int(a[k]) == int(b[k]) for k in tracked) and {int(a[k]) for k in tracked} == {0, 4}  # 0: unused
    var = [k for k in a if k.endswith("running_var")]
    # global-batch statistics (values >= 0.65; measured <= 3.8e-3 relative after the drift of steps 3-4)
    assert all(torch.allclose(a[k], b[k], rtol=1e-2) for k in var)
