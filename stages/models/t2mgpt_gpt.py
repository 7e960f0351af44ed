"""T2M-GPT text-conditioned code transformer, shaped like the released ``Text2Motion_Transformer``.

A text feature (CLIP width) goes through a Linear into position 0; motion codes follow. Fixed sin-cos
positions are added (a learned ``pos_embedding`` table exists, unused, as released). Two stacks of
pre-LN causal blocks (``trans_base``, ``trans_head``), then LayerNorm and a bias-free Linear to the
``num_vq`` codes + End. Token ids: codes 0..num_vq-1, End = num_vq, Pad = num_vq + 1.
Architecture and counts: ``humanml3d_t2mgpt.md`` §5.6; names follow the released state dict
(``trans_base.tok_emb.weight``, ``trans_head.head.weight``, ...). Device is the caller's choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from stages.models.t2mgpt_vq import load_released, released_state_dict  # noqa: F401  (re-exported)


@dataclass(frozen=True)
class GPTConfig:
    """GPT hyper-parameters; the defaults are the README configuration (``paper``)."""

    num_vq: int = 512
    embed_dim: int = 1024
    clip_dim: int = 512
    block_size: int = 51
    num_layers: int = 9
    n_head: int = 16
    drop_out_rate: float = 0.1
    fc_rate: int = 4

    @property
    def end_id(self) -> int:
        return self.num_vq

    @property
    def pad_id(self) -> int:
        return self.num_vq + 1


GPT_PRESETS: dict[str, GPTConfig] = {
    # 228,363,264 trainable parameters (humanml3d_t2mgpt.md §5.6)
    "paper": GPTConfig(),
    # trains on a CPU in minutes; pairs with the tiny VQ-VAE (64 codes)
    "tiny": GPTConfig(num_vq=64, embed_dim=64, num_layers=2, n_head=4),
}


def sincos_table(length: int, dim: int) -> Tensor:
    """(length, dim) fixed positions: sin on even, cos on odd channels, wavelengths up to 10000."""
    if dim % 2:
        raise ValueError(f"sin-cos positions need an even width, got {dim}")
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)
    return table


class FixedPositions(nn.Module):
    """Holds the sin-cos table as a frozen parameter ``embed`` of shape (block_size, 1, dim), as released."""

    def __init__(self, length: int, dim: int):
        super().__init__()
        self.embed = nn.Parameter(sincos_table(length, dim)[:, None, :], requires_grad=False)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.embed[: x.shape[1], 0][None]


class CausalSelfAttention(nn.Module):
    """Multi-head self-attention with separate key/query/value/proj Linears and a causal ``mask`` buffer."""

    def __init__(self, cfg: GPTConfig):
        super().__init__()
        if cfg.embed_dim % cfg.n_head:
            raise ValueError(f"GPTConfig: embed_dim {cfg.embed_dim} is not divisible by n_head {cfg.n_head}")
        d = cfg.embed_dim
        self.key, self.query, self.value = nn.Linear(d, d), nn.Linear(d, d), nn.Linear(d, d)
        self.attn_drop = nn.Dropout(cfg.drop_out_rate)
        self.resid_drop = nn.Dropout(cfg.drop_out_rate)
        self.proj = nn.Linear(d, d)
        bs = cfg.block_size
        self.register_buffer("mask", torch.tril(torch.ones(bs, bs)).view(1, 1, bs, bs))
        self.n_head = cfg.n_head

    def forward(self, x: Tensor) -> Tensor:
        b, t, c = x.shape
        heads = (b, t, self.n_head, c // self.n_head)
        q = self.query(x).view(heads).transpose(1, 2)
        k = self.key(x).view(heads).transpose(1, 2)
        v = self.value(x).view(heads).transpose(1, 2)
        allowed = self.mask[:, :, :t, :t] > 0
        p = self.attn_drop.p if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed, dropout_p=p)
        return self.resid_drop(self.proj(y.transpose(1, 2).reshape(b, t, c)))


class Block(nn.Module):
    """Pre-LN transformer block: x + attn(ln1(x)), then x + mlp(ln2(x)) (GELU MLP with dropout)."""

    def __init__(self, cfg: GPTConfig):
        super().__init__()
        d = cfg.embed_dim
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = CausalSelfAttention(cfg)
        self.mlp = nn.Sequential(nn.Linear(d, cfg.fc_rate * d), nn.GELU(), nn.Linear(cfg.fc_rate * d, d),
                                 nn.Dropout(cfg.drop_out_rate))

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


def _init_weights(module: nn.Module) -> None:
    """GPT-2 style initialisation, as released: N(0, 0.02) weights, zero biases, unit LayerNorms."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, 0.0, 0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


class TransBase(nn.Module):
    """Condition + token embedding, positions, first block stack (released ``CrossCondTransBase``)."""

    def __init__(self, cfg: GPTConfig):
        super().__init__()
        self.tok_emb = nn.Embedding(cfg.num_vq + 2, cfg.embed_dim)
        self.cond_emb = nn.Linear(cfg.clip_dim, cfg.embed_dim)
        self.pos_embedding = nn.Embedding(cfg.block_size, cfg.embed_dim)  # unused, as released
        self.blocks = nn.Sequential(*[Block(cfg) for _ in range(cfg.num_layers)])
        self.pos_embed = FixedPositions(cfg.block_size, cfg.embed_dim)
        self.apply(_init_weights)

    def forward(self, idxs: Tensor, clip_feature: Tensor) -> Tensor:
        x = self.cond_emb(clip_feature)[:, None, :]
        if idxs.shape[1]:
            x = torch.cat([x, self.tok_emb(idxs)], dim=1)
        return self.blocks(self.pos_embed(x))


class TransHead(nn.Module):
    """Second block stack, final LayerNorm and bias-free logits Linear (released ``CrossCondTransHead``)."""

    def __init__(self, cfg: GPTConfig):
        super().__init__()
        self.blocks = nn.Sequential(*[Block(cfg) for _ in range(cfg.num_layers)])
        self.ln_f = nn.LayerNorm(cfg.embed_dim)
        self.head = nn.Linear(cfg.embed_dim, cfg.num_vq + 1, bias=False)
        self.apply(_init_weights)

    def forward(self, x: Tensor) -> Tensor:
        return self.head(self.ln_f(self.blocks(x)))


class T2MGPT(nn.Module):
    """Text-to-motion-code GPT: ``forward`` for teacher forcing, ``sample`` for generation."""

    def __init__(self, cfg: GPTConfig = GPTConfig()):
        super().__init__()
        self.cfg = cfg
        self.trans_base = TransBase(cfg)
        self.trans_head = TransHead(cfg)

    @property
    def end_id(self) -> int:
        return self.cfg.num_vq

    @property
    def pad_id(self) -> int:
        return self.cfg.num_vq + 1

    def forward(self, idxs: Tensor, clip_feature: Tensor) -> Tensor:
        """idxs (B, L) int64, L <= block_size - 1; clip_feature (B, clip_dim) -> logits (B, L + 1, num_vq + 1)."""
        if idxs.ndim != 2 or clip_feature.ndim != 2 or idxs.shape[0] != clip_feature.shape[0]:
            raise ValueError(f"T2MGPT: expected idxs (B, L) and clip_feature (B, {self.cfg.clip_dim}), got "
                             f"{tuple(idxs.shape)} and {tuple(clip_feature.shape)}")
        if idxs.shape[1] > self.cfg.block_size - 1:
            raise ValueError(f"T2MGPT: {idxs.shape[1]} tokens exceed block_size - 1 = {self.cfg.block_size - 1}")
        if clip_feature.shape[1] != self.cfg.clip_dim:
            raise ValueError(f"T2MGPT: clip_feature width {clip_feature.shape[1]} != clip_dim {self.cfg.clip_dim}")
        return self.trans_head(self.trans_base(idxs.long(), clip_feature.float()))

    @torch.no_grad()
    def sample(self, clip_feature: Tensor, categorical: bool = False,
               generator: torch.Generator | None = None) -> list[Tensor]:
        """Generate codes for each row of ``clip_feature``: greedy (argmax) or drawn from the softmax
        with ``generator``; a row stops at End and keeps at most block_size - 1 codes (End excluded).

        Runs in the module's current mode; call ``.eval()`` first to switch dropout off.
        """
        b = clip_feature.shape[0]
        device = clip_feature.device
        seq = torch.empty(b, 0, dtype=torch.long, device=device)
        limit = self.cfg.block_size - 1
        lengths = torch.full((b,), limit, dtype=torch.long, device=device)
        done = torch.zeros(b, dtype=torch.bool, device=device)
        for step in range(limit):
            logits = self.forward(seq, clip_feature)[:, -1, :]
            if categorical:
                nxt = torch.multinomial(F.softmax(logits.float(), dim=-1), 1, generator=generator)[:, 0]
            else:
                nxt = logits.argmax(dim=-1)
            ended = (nxt == self.end_id) & ~done
            lengths[ended] = step
            done |= ended
            if bool(done.all()):
                break
            seq = torch.cat([seq, nxt[:, None]], dim=1)
        return [seq[i, : int(lengths[i])].clone() for i in range(b)]
