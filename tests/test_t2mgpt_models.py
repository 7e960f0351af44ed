"""T2M-GPT models (stages/models): parameter counts, frame arithmetic, the EMA/reset quantizer on
hand-computed batches, straight-through gradients, causal masking, sampling, released-checkpoint
loading and the ``models summary`` command."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import pytest
import torch

from stages.cli import add_command
from stages.models.summary import summarize
from stages.models.t2mgpt_gpt import GPT_PRESETS, T2MGPT
from stages.models.t2mgpt_vq import (VQ_PRESETS, VQVAE, QuantizeEMAReset, load_released,
                                     released_state_dict)

# Released-checkpoint layout, written out from reading Mael-zys/T2M-GPT models/{vqvae,encdec,resnet,
# t2m_trans,pos_encoding}.py (humanml3d_t2mgpt.md §5.3, §5.6), independently of our modules.
PAPER_VQ_TRAINABLE = 19_436_807
PAPER_VQ_CODEBOOK = 512 * 512
PAPER_GPT_TRAINABLE = 228_363_264
PAPER_GPT_ALL_PARAMS = 228_415_488
HAND_KEYS = {  # a few released names and shapes, as in net_last.pth / net_best_fid.pth
    "vqvae.encoder.model.0.weight": (512, 263, 3),
    "vqvae.encoder.model.2.0.weight": (512, 512, 4),
    "vqvae.encoder.model.2.1.model.0.conv1.weight": (512, 512, 3),
    "vqvae.encoder.model.3.1.model.2.conv2.weight": (512, 512, 1),
    "vqvae.encoder.model.4.bias": (512,),
    "vqvae.decoder.model.2.0.model.1.conv1.bias": (512,),
    "vqvae.decoder.model.3.2.weight": (512, 512, 3),
    "vqvae.decoder.model.6.weight": (263, 512, 3),
    "vqvae.quantizer.codebook": (512, 512),
}
HAND_GPT_KEYS = {
    "trans_base.tok_emb.weight": (514, 1024),
    "trans_base.cond_emb.weight": (1024, 512),
    "trans_base.pos_embedding.weight": (51, 1024),
    "trans_base.pos_embed.embed": (51, 1, 1024),
    "trans_base.blocks.0.attn.mask": (1, 1, 51, 51),
    "trans_base.blocks.8.mlp.0.weight": (4096, 1024),
    "trans_head.blocks.3.attn.query.bias": (1024,),
    "trans_head.blocks.8.mlp.2.weight": (1024, 4096),
    "trans_head.ln_f.weight": (1024,),
    "trans_head.head.weight": (513, 1024),
}


def released_vq_table(width=512, code_dim=512, nb_code=512, down_t=2, depth=3, dim=263) -> dict[str, tuple]:
    """Names and shapes of a released HumanVQVAE state dict (prefix ``vqvae.``)."""
    t: dict[str, tuple] = {}

    def conv(name, cout, cin, k):
        t[f"vqvae.{name}.weight"], t[f"vqvae.{name}.bias"] = (cout, cin, k), (cout,)

    def res(prefix):
        for j in range(depth):
            conv(f"{prefix}.model.{j}.conv1", width, width, 3)
            conv(f"{prefix}.model.{j}.conv2", width, width, 1)

    conv("encoder.model.0", width, dim, 3)
    for lvl in range(down_t):
        conv(f"encoder.model.{2 + lvl}.0", width, width, 4)
        res(f"encoder.model.{2 + lvl}.1")
    conv(f"encoder.model.{2 + down_t}", code_dim, width, 3)
    conv("decoder.model.0", width, code_dim, 3)
    for lvl in range(down_t):
        res(f"decoder.model.{2 + lvl}.0")
        conv(f"decoder.model.{2 + lvl}.2", width, width, 3)
    conv(f"decoder.model.{2 + down_t}", width, width, 3)
    conv(f"decoder.model.{4 + down_t}", dim, width, 3)
    t["vqvae.quantizer.codebook"] = (nb_code, code_dim)
    return t


def released_gpt_table(num_vq=512, d=1024, clip=512, bs=51, layers=9, fc=4) -> dict[str, tuple]:
    """Names and shapes of a released Text2Motion_Transformer state dict."""
    t: dict[str, tuple] = {"trans_base.tok_emb.weight": (num_vq + 2, d), "trans_base.cond_emb.weight": (d, clip),
                           "trans_base.cond_emb.bias": (d,), "trans_base.pos_embedding.weight": (bs, d),
                           "trans_base.pos_embed.embed": (bs, 1, d)}
    for stack in ("trans_base", "trans_head"):
        for i in range(layers):
            p = f"{stack}.blocks.{i}"
            for ln in ("ln1", "ln2"):
                t[f"{p}.{ln}.weight"] = t[f"{p}.{ln}.bias"] = (d,)
            for lin in ("key", "query", "value", "proj"):
                t[f"{p}.attn.{lin}.weight"], t[f"{p}.attn.{lin}.bias"] = (d, d), (d,)
            t[f"{p}.attn.mask"] = (1, 1, bs, bs)
            t[f"{p}.mlp.0.weight"], t[f"{p}.mlp.0.bias"] = (fc * d, d), (fc * d,)
            t[f"{p}.mlp.2.weight"], t[f"{p}.mlp.2.bias"] = (d, fc * d), (d,)
    t["trans_head.ln_f.weight"] = t["trans_head.ln_f.bias"] = (d,)
    t["trans_head.head.weight"] = (num_vq + 1, d)
    return t


def our_table(module) -> dict[str, tuple]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items() if not k.endswith("_extra_state")}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: tiny ops stay fast even when other processes share the cores."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def paper_vq():
    torch.manual_seed(0)
    return VQVAE(VQ_PRESETS["paper"])


@pytest.fixture(scope="module")
def paper_gpt():
    torch.manual_seed(0)
    return T2MGPT(GPT_PRESETS["paper"])


def tiny_vq(**changes) -> VQVAE:
    torch.manual_seed(1)
    return VQVAE(dataclasses.replace(VQ_PRESETS["tiny"], **changes))


def tiny_gpt() -> T2MGPT:
    torch.manual_seed(2)
    return T2MGPT(GPT_PRESETS["tiny"]).eval()


# -- parameter counts and names -----------------------------------------------------------------

def test_released_tables_have_the_documented_counts():
    vq = released_vq_table()
    assert sum(math.prod(s) for s in vq.values()) == PAPER_VQ_TRAINABLE + PAPER_VQ_CODEBOOK
    gpt = released_gpt_table()
    masks = sum(math.prod(s) for k, s in gpt.items() if k.endswith(".mask"))
    assert masks == 18 * 51 * 51
    assert sum(math.prod(s) for s in gpt.values()) - masks == PAPER_GPT_ALL_PARAMS
    for key, shape in HAND_KEYS.items():
        assert vq[key] == shape, key
    for key, shape in HAND_GPT_KEYS.items():
        assert gpt[key] == shape, key


def test_paper_vq_counts_names_and_dilations(paper_vq):
    assert sum(p.numel() for p in paper_vq.parameters() if p.requires_grad) == PAPER_VQ_TRAINABLE
    assert sum(p.numel() for p in paper_vq.parameters() if not p.requires_grad) == 0
    assert paper_vq.quantizer.codebook.shape == (512, 512)
    assert "vqvae.quantizer.codebook" not in dict(paper_vq.named_parameters())
    assert our_table(paper_vq) == released_vq_table()
    enc_stack, dec_stack = paper_vq.encoder.model[2][1].model, paper_vq.decoder.model[2][0].model
    assert [blk.conv1.dilation[0] for blk in enc_stack] == [9, 3, 1]
    assert [blk.conv1.dilation[0] for blk in dec_stack] == [9, 3, 1]
    assert next(paper_vq.parameters()).device.type == "cpu"


def test_paper_gpt_counts_and_names(paper_gpt):
    params = list(paper_gpt.parameters())
    assert sum(p.numel() for p in params if p.requires_grad) == PAPER_GPT_TRAINABLE
    assert sum(p.numel() for p in params) == PAPER_GPT_ALL_PARAMS
    assert paper_gpt.trans_base.pos_embedding.weight.requires_grad  # unused but trainable, as released
    assert not paper_gpt.trans_base.pos_embed.embed.requires_grad
    assert our_table(paper_gpt) == released_gpt_table()


# -- VQ-VAE shapes ----------------------------------------------------------------------------

@pytest.mark.parametrize("frames, codes", [(64, 16), (41, 10), (199, 49)])
def test_frame_arithmetic(frames, codes):
    vq = tiny_vq().train()
    x = torch.randn(2, frames, 263)
    out, commit, perplexity = vq(x)
    assert out.shape == (2, 4 * codes, 263)
    assert commit.ndim == 0 and perplexity.ndim == 0
    ids = vq.encode(x)
    assert ids.shape == (2, codes) and ids.dtype == torch.int64
    assert vq.decode(ids).shape == (2, 4 * codes, 263)


def test_paper_frame_arithmetic(paper_vq):
    paper_vq.eval()
    x = torch.randn(1, 199, 263)
    with torch.no_grad():
        assert paper_vq(x)[0].shape == (1, 196, 263)
    assert paper_vq.encode(x).shape == (1, 49)


def test_bad_inputs_raise():
    vq = tiny_vq()
    with pytest.raises(ValueError, match="263"):
        vq(torch.randn(1, 64, 250))
    with pytest.raises(ValueError, match="fewer than one code"):
        vq.encode(torch.randn(1, 3, 263))
    with pytest.raises(ValueError, match=r"\[0, 64\)"):
        vq.decode(torch.tensor([[0, 64]]))


# -- quantizer ----------------------------------------------------------------------------------

def as_ncT(rows):
    """(T, C) row list -> (1, C, T) tensor, the quantizer's input layout."""
    return torch.tensor(rows, dtype=torch.float32).t()[None].contiguous()


def test_ema_update_and_dead_code_reset_by_hand():
    q = QuantizeEMAReset(nb_code=3, code_dim=2, mu=0.5).train()
    # step 1: codebook <- first 3 vectors; ids 0, 1, 2, 1
    out, commit, perplexity = q(as_ncT([[0, 0], [1, 0], [0, 1], [10, 9]]))
    assert torch.equal(out[0].t(), torch.tensor([[0., 0.], [1., 0.], [0., 1.], [1., 0.]]))  # pre-update codes
    assert commit.item() == pytest.approx((81 + 81) / 8)
    assert perplexity.item() == pytest.approx(2 ** 1.5, rel=1e-5)            # p = 1/4, 1/2, 1/4
    assert torch.allclose(q.code_count, torch.tensor([1.0, 1.5, 1.0]))
    assert torch.allclose(q.code_sum, torch.tensor([[0., 0.], [6., 4.5], [0., 1.]]))
    assert torch.allclose(q.codebook, torch.tensor([[0., 0.], [4., 3.], [0., 1.]]))
    # step 2: ids 0, 1, 1, 1 -> code 2's EMA count 0.5 < 1 -> reset to the batch's 3rd vector
    out, commit, perplexity = q(as_ncT([[0.1, 0.1], [4, 3], [4, 3.2], [5, 5]]))
    assert commit.item() == pytest.approx((0.02 + 0.04 + 5.0) / 8, rel=1e-5)  # against the pre-update codebook
    assert perplexity.item() == pytest.approx(math.exp(-(0.25 * math.log(0.25) + 0.75 * math.log(0.75))), rel=1e-5)
    assert torch.allclose(q.code_count, torch.tensor([1.0, 2.25, 0.5]))
    assert torch.allclose(q.code_sum, torch.tensor([[0.05, 0.05], [9.5, 7.85], [0.0, 0.5]]))  # sum of 2 not reset
    expected = torch.tensor([[0.05, 0.05], [9.5 / 2.25, 7.85 / 2.25], [4.0, 3.2]])
    assert torch.allclose(q.codebook, expected, atol=1e-6)


def test_codebook_init_tiles_with_small_noise_when_the_batch_is_short():
    torch.manual_seed(0)
    q = QuantizeEMAReset(nb_code=8, code_dim=4, mu=1.0).train()
    x = torch.arange(12, dtype=torch.float32).view(3, 4)  # 3 vectors for 8 codes
    q(x.t()[None].contiguous())
    tiled = x[torch.arange(8) % 3]
    diff = (q.codebook - tiled).abs()
    assert diff.max() < 5 * 0.01 / math.sqrt(4) and diff.max() > 0


def test_eval_mode_never_updates_and_straight_through_gradient():
    q = QuantizeEMAReset(nb_code=3, code_dim=2, mu=0.5).train()
    q(as_ncT([[0, 0], [1, 0], [0, 1]]))
    q.eval()
    book, sums, counts = q.codebook.clone(), q.code_sum.clone(), q.code_count.clone()
    z = as_ncT([[0.2, 0.1], [5, 5], [0, 2]]).requires_grad_()
    out, commit, _ = q(z)
    assert torch.equal(q.codebook, book) and torch.equal(q.code_sum, sums) and torch.equal(q.code_count, counts)
    weights = torch.randn_like(out)
    (out * weights).sum().backward()
    assert torch.allclose(z.grad, weights)  # identity gradient through the bottleneck
    fresh = QuantizeEMAReset(nb_code=3, code_dim=2).eval()
    fresh(as_ncT([[1, 2], [3, 4], [5, 6]]))
    assert not fresh.initialised and torch.count_nonzero(fresh.codebook) == 0


def test_vq_codebook_starts_from_first_batch_and_gradients_reach_the_encoder():
    vq = tiny_vq(mu=1.0).train()                     # mu = 1: the EMA keeps the initial codebook
    x = torch.randn(8, 64, 263)
    with torch.no_grad():
        z = vq.encoder(x.permute(0, 2, 1)).permute(0, 2, 1).reshape(-1, 64)
    out, commit, _ = vq(x)
    assert torch.allclose(vq.quantizer.codebook, z[:64], atol=1e-6)
    (out.square().mean() + 0.02 * commit).backward()
    first_conv = vq.encoder.model[0].weight.grad
    assert first_conv is not None and first_conv.abs().sum() > 0
    assert vq.decoder.model[-1].weight.grad.abs().sum() > 0
    before = vq.quantizer.codebook.clone()
    vq.encode(torch.randn(2, 64, 263))               # train mode, yet no update
    assert torch.equal(vq.quantizer.codebook, before)


def test_state_dict_carries_the_ema_state_for_exact_resume():
    a = tiny_vq().train()
    x1, x2 = torch.randn(4, 64, 263), torch.randn(4, 64, 263)
    a(x1)
    sd = a.state_dict()
    assert all(isinstance(v, torch.Tensor) for v in sd.values())  # numpy/npz-friendly
    b = VQVAE(VQ_PRESETS["tiny"]).train()
    b.load_state_dict({k: torch.from_numpy(v.numpy().copy()) for k, v in sd.items()})
    assert b.quantizer.initialised and torch.equal(b.quantizer.code_sum, a.quantizer.code_sum)
    a(x2)
    b(x2)
    assert torch.equal(a.quantizer.codebook, b.quantizer.codebook)
    with pytest.raises(ValueError, match="extra state"):
        b.load_state_dict(dict(sd, **{"vqvae.quantizer._extra_state": torch.zeros(3, 3)}))


# -- GPT ----------------------------------------------------------------------------------------

def test_gpt_shapes_and_limits():
    gpt = tiny_gpt()
    clip = torch.randn(3, 512)
    assert gpt(torch.randint(0, 64, (3, 7)), clip).shape == (3, 8, 65)
    assert gpt(torch.zeros(3, 0, dtype=torch.long), clip).shape == (3, 1, 65)
    assert gpt(torch.full((3, 50), gpt.pad_id), clip).shape == (3, 51, 65)
    with pytest.raises(ValueError, match="block_size"):
        gpt(torch.zeros(3, 51, dtype=torch.long), clip)


def test_gpt_is_causal_and_ignores_the_learned_positions():
    gpt = tiny_gpt()
    clip = torch.randn(2, 512)
    a = torch.randint(0, 64, (2, 10))
    b = a.clone()
    b[:, -1] = (a[:, -1] + 1) % 64
    with torch.no_grad():
        la, lb = gpt(a, clip), gpt(b, clip)
        assert torch.allclose(la[:, :10], lb[:, :10], atol=1e-6)
        assert not torch.allclose(la[:, 10], lb[:, 10], atol=1e-4)
        c = a.clone()
        c[:, 0] = (a[:, 0] + 1) % 64
        assert not torch.allclose(gpt(c, clip)[:, 2:], la[:, 2:], atol=1e-4)
        gpt.trans_base.pos_embedding.weight.add_(1.0)  # unused, as released
        assert torch.equal(gpt(a, clip), la)


def test_attention_equals_the_masked_softmax_formula():
    attn = tiny_gpt().trans_base.blocks[0].attn
    x = torch.randn(2, 9, 64)
    with torch.no_grad():
        q, k, v = (lin(x).view(2, 9, 4, 16).transpose(1, 2) for lin in (attn.query, attn.key, attn.value))
        scores = (q @ k.transpose(-2, -1)) / 4.0
        scores = scores.masked_fill(torch.tril(torch.ones(9, 9)) == 0, float("-inf"))
        expected = attn.proj((scores.softmax(-1) @ v).transpose(1, 2).reshape(2, 9, 64))
        assert torch.allclose(attn(x), expected, atol=1e-6)


def test_sample_stops_at_end_per_row():
    gpt = tiny_gpt()
    stop_at = torch.tensor([0, 2, 5, 99])  # the last row never emits End

    def scripted(idxs, clip):
        logits = torch.zeros(idxs.shape[0], idxs.shape[1] + 1, 65)
        step = idxs.shape[1]
        logits[:, -1, 7] = 1.0
        logits[stop_at == step, -1, gpt.end_id] = 2.0
        return logits

    gpt.forward = scripted
    rows = gpt.sample(torch.zeros(4, 512))
    assert [len(r) for r in rows] == [0, 2, 5, 50]
    assert all(bool((r == 7).all()) for r in rows)


def test_sample_real_model_greedy_end_and_categorical_reproducible():
    gpt = tiny_gpt()
    clip = torch.randn(3, 512)
    with torch.no_grad():  # make End the argmax everywhere: ln_f outputs ones, only End's row is non-zero
        gpt.trans_head.ln_f.weight.zero_()
        gpt.trans_head.ln_f.bias.fill_(1.0)
        gpt.trans_head.head.weight.zero_()
        gpt.trans_head.head.weight[gpt.end_id] = 1.0
    assert [len(r) for r in gpt.sample(clip)] == [0, 0, 0]
    gpt = tiny_gpt()
    draws = [gpt.sample(clip, categorical=True, generator=torch.Generator().manual_seed(5)) for _ in range(2)]
    assert all(torch.equal(x, y) for x, y in zip(*draws))
    for row in draws[0]:
        assert row.dtype == torch.int64 and len(row) <= 50
        assert row.numel() == 0 or (int(row.min()) >= 0 and int(row.max()) < 64)
    other = gpt.sample(clip, categorical=True, generator=torch.Generator().manual_seed(6))
    assert any(not torch.equal(x, y) for x, y in zip(draws[0], other))


# -- released checkpoints --------------------------------------------------------------------------

def synthetic_checkpoint(table: dict[str, tuple], seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    sd = {}
    for name, shape in table.items():
        if name.endswith(".mask"):
            sd[name] = torch.tril(torch.ones(shape[-1], shape[-1])).view(shape)
        else:
            sd[name] = torch.randn(shape, generator=g) * 0.02
    return sd


def test_released_vq_checkpoint_loads_strictly(paper_vq, tmp_path):
    sd = synthetic_checkpoint(released_vq_table(), seed=3)
    path = tmp_path / "net_last.pth"
    torch.save({"net": sd}, path)
    loaded = released_state_dict(torch.load(path, weights_only=True))
    vq = VQVAE(VQ_PRESETS["paper"])
    load_released(vq, loaded)
    own = vq.state_dict()
    for key in HAND_KEYS:
        assert torch.equal(own[key], sd[key]), key
    assert vq.quantizer.initialised and torch.equal(vq.quantizer.code_sum, sd["vqvae.quantizer.codebook"])
    x = torch.randn(1, 64, 263)
    assert vq.encode(x).shape == (1, 16)
    unprefixed = {k.removeprefix("vqvae."): v for k, v in sd.items()}  # a VQVAE_251 state dict
    load_released(VQVAE(VQ_PRESETS["paper"]), unprefixed)


def test_released_gpt_checkpoint_loads_strictly(tmp_path):
    cfg = GPT_PRESETS["tiny"]
    sd = synthetic_checkpoint(released_gpt_table(num_vq=cfg.num_vq, d=cfg.embed_dim, clip=cfg.clip_dim,
                                                 bs=cfg.block_size, layers=cfg.num_layers), seed=4)
    path = tmp_path / "net_best_fid.pth"
    torch.save({"trans": sd}, path)
    gpt = T2MGPT(cfg)
    load_released(gpt, released_state_dict(torch.load(path, weights_only=True)))
    assert torch.equal(gpt.trans_head.head.weight, sd["trans_head.head.weight"])
    assert torch.equal(gpt.trans_base.pos_embed.embed, sd["trans_base.pos_embed.embed"])


def test_load_released_rejects_wrong_names_and_shapes():
    vq = tiny_vq()
    table = released_vq_table(width=64, code_dim=64, nb_code=64, depth=2)
    sd = synthetic_checkpoint(table, seed=5)
    load_released(vq, sd)
    missing = dict(sd)
    del missing["vqvae.decoder.model.6.bias"]
    with pytest.raises(ValueError, match="missing"):
        load_released(vq, missing)
    wrong = dict(sd, **{"vqvae.quantizer.codebook": torch.zeros(32, 64)})
    with pytest.raises(ValueError, match="vqvae.quantizer.codebook"):
        load_released(vq, wrong)
    with pytest.raises(ValueError, match="unexpected"):
        load_released(vq, dict(sd, extra=torch.zeros(1)))
    with pytest.raises(ValueError, match="not a T2M-GPT checkpoint"):
        released_state_dict({"optimizer": {}})


# -- summary ------------------------------------------------------------------------------------

def parse(argv):
    parser = argparse.ArgumentParser(prog="motionpipe")
    add_command(parser.add_subparsers(dest="command"), "models")
    return parser.parse_args(argv)


def test_summary_cli_json(capsys):
    args = parse(["models", "summary", "t2mgpt-vq", "--preset", "paper", "--json"])
    assert args.func(args) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["model"] == "t2mgpt-vq" and info["preset"] == "paper"
    assert (info["trainable"], info["buffers"]) == (PAPER_VQ_TRAINABLE, PAPER_VQ_CODEBOOK)
    assert info["total"] == PAPER_VQ_TRAINABLE + PAPER_VQ_CODEBOOK and info["config"]["nb_code"] == 512
    args = parse(["models", "summary", "t2mgpt-gpt", "--json"])
    args.func(args)
    info = json.loads(capsys.readouterr().out)
    assert info["trainable"] == PAPER_GPT_TRAINABLE and info["frozen"] == 51 * 1024
    assert info["buffers"] == 18 * 51 * 51 and info["config"]["embed_dim"] == 1024
    args = parse(["models", "summary", "t2mgpt-gpt", "--preset", "tiny"])
    args.func(args)
    assert "t2mgpt-gpt (tiny):" in capsys.readouterr().out
    assert summarize("t2mgpt-vq", "tiny")["config"]["width"] == 64
    with pytest.raises(ValueError, match="unknown model"):
        summarize("no-such-model", "paper")
    with pytest.raises(SystemExit):
        parse(["models", "summary", "t2mgpt-vq", "--preset", "huge"])
