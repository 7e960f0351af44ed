"""UM-CVAE (ECCV 2022), the released ``gcntcnfilmin`` architecture, written from the notes.

Sources: shared notes ``models_dsag_umcvae.md`` §3 (layers, widths, gating, FiLM, losses, bank) and
§1.5 (6D conventions); parameter *names and shapes* follow ``ZcyMonkey/UM-CVAE``
``src/models/architectures/gcntcnfilmin.py`` so that a released ``state_dict`` loads
(:func:`released_state_dict`). No code was copied.

Input / output: ``x`` (B, J+1, 6, T) in the ACTOR representation: J joint rotations in PyTorch3D
**row** 6D (:attr:`SixDConvention.ROWS`) plus one translation row (x, y, z, 0, 0, 0);
``T = num_frames`` is fixed at construction (the gating networks, the time-dependent adjacencies
and the modulation layer depend on it).

* Action-agnostic encoder: (B, 6(J+1), T) -> 6 stride-2 Conv1d (kernels 15, 15, 7, 7, 1, 1, reflect
  padding, GELU; each time step standardised across its channels before the 4th) -> (B, 6(J+1))
  -> mu, logvar.
* Action-aware encoder: the label's learnable 6-vector appended as node J+1 at every frame ->
  4 gated graph layers (6 -> 64 -> 256 -> 64 -> 6; each with its own 4-expert gating network over
  time-dependent adjacencies (T, V, V)) -> 2 Conv1d TCN layers (k 15, reflect, GELU) ->
  ``modulation`` Linear -> gamma (first half), beta (second half).
* Decoder (never sees the label): z' = gamma * z + beta (gamma through Dropout(0.1) in training),
  repeated over T + sinusoidal positions (dropout 0.1) -> Linear -> 4-layer GRU -> Linear ->
  (B, J+1, 6, T), padded frames zeroed.

Gating dropout: the released code builds ``nn.Dropout(0.7)`` inside ``forward``, so it is active in
eval mode too (``gating_dropout_mode="released"``); the default ``"train"`` turns it off in eval.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

GATING_MODES = ("train", "released")


@dataclass(frozen=True)
class UMCVAEConfig:
    """Sizes of one UM-CVAE. ``rows`` = J + 1 (joint rotations + the translation row)."""

    rows: int = 25                       # 24 SMPL rotations + translation (HumanAct12 / UESTC)
    feats: int = 6
    num_frames: int = 64                 # the evaluation scripts' T (models_dsag_umcvae.md §3.1)
    num_classes: int = 12
    latent_dim: int = 256
    gcn_channels: tuple[int, ...] = (64, 256, 64)   # hidden widths of the 4 graph layers (6 -> ... -> 6)
    gating_hidden: int = 256
    num_experts: int = 4
    content_kernels: tuple[int, ...] = (15, 15, 7, 7, 1, 1)
    norm_before: int = 3                 # per-time-step normalisation before content layer index 3
    label_kernel: int = 15
    label_layers: int = 2
    gru_layers: int = 4
    gcn_dropout: float = 0.7             # after each graph layer's 1x1 conv + BN
    gating_dropout: float = 0.7          # drop probability (the code's "keep_prob" name is wrong)
    gating_dropout_mode: str = "train"   # "train" (off in eval) | "released" (always on)
    film_dropout: float = 0.1            # on gamma, training only
    pe_dropout: float = 0.1
    pe_max_len: int = 5000               # sequence_pos_encoder.pe buffer (5000, 1, latent)

    def __post_init__(self):
        if self.gating_dropout_mode not in GATING_MODES:
            raise ValueError(f"gating_dropout_mode must be one of {GATING_MODES}, not {self.gating_dropout_mode!r}")
        t = self.num_frames
        for i, k in enumerate(self.content_kernels):
            if k % 2 != 1 or (k - 1) // 2 >= t:
                raise ValueError(f"content layer {i}: kernel {k} does not fit T = {t} with reflect padding")
            t = (t + 1) // 2
        if t != 1:
            raise ValueError(f"{len(self.content_kernels)} stride-2 content layers reduce T = {self.num_frames} "
                             f"to {t}, not 1 (models_dsag_umcvae.md §3.1: 33 <= T <= 64 for 6 layers)")
        if (self.label_kernel - 1) // 2 >= self.num_frames:
            raise ValueError(f"label kernel {self.label_kernel} does not fit T = {self.num_frames}")

    @property
    def nodes(self) -> int:
        return self.rows + 1             # + the label node

    @property
    def content_dim(self) -> int:
        return self.rows * self.feats

    @property
    def label_dim(self) -> int:
        return self.nodes * self.feats


PRESETS: dict[str, UMCVAEConfig] = {
    # the released HumanAct12 model (num_classes=40 for UESTC, 20 for BABEL with rows=23)
    "paper": UMCVAEConfig(),
    # same structure, small sizes and T = 16 (kernels shrunk so that reflect padding fits)
    # (graph and gating dropout 0.1 instead of 0.7 so that a few clips overfit in ~100 steps)
    "tiny": UMCVAEConfig(num_frames=16, latent_dim=32, gcn_channels=(8, 16, 8), gating_hidden=16,
                         gcn_dropout=0.1, gating_dropout=0.1,
                         content_kernels=(7, 7, 3, 3, 1, 1), label_kernel=5, gru_layers=2, pe_max_len=64),
}

# documented counts (tests/test_umcvae.py checks them)
PAPER_TRAINABLE = 175_806_123            # HumanAct12, 12 classes
PAPER_TRAINABLE_UESTC = 175_813_459      # 40 classes: + 28 * (6 + 256)
PAPER_GATING = 166_402_064               # the four gating networks


def build_umcvae(preset: str = "paper", **overrides: Any):
    """``(UMCVAE, UMCVAEConfig)`` of ``preset`` with field overrides (e.g. ``num_classes=40``)."""
    if preset not in PRESETS:
        raise ValueError(f"umcvae: unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    cfg = dataclasses.replace(PRESETS[preset], **overrides) if overrides else PRESETS[preset]
    return UMCVAE(cfg), cfg


def config_from_dict(d: dict) -> UMCVAEConfig:
    """Inverse of ``dataclasses.asdict`` (tuples restored)."""
    known = {f.name for f in dataclasses.fields(UMCVAEConfig)}
    return UMCVAEConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in known})


class GatedGraphConv(nn.Module):
    """x'[n,c,t,w] = sum_v x[n,c,t,v] A_s[n,t,v,w], A_s = sum_k w_k A_k; w = softmax of a 3-layer
    gating MLP on the whole flattened input (released names: gating_layer0..2, A)."""

    def __init__(self, cfg: UMCVAEConfig, in_channels: int):
        super().__init__()
        self.cfg = cfg
        self.feature_size = in_channels * cfg.num_frames * cfg.nodes
        self.gating_layer0 = nn.Linear(self.feature_size, cfg.gating_hidden)
        self.gating_layer1 = nn.Linear(cfg.gating_hidden, cfg.gating_hidden)
        self.gating_layer2 = nn.Linear(cfg.gating_hidden, cfg.num_experts)
        self.A = nn.Parameter(torch.empty(cfg.num_experts, cfg.num_frames, cfg.nodes, cfg.nodes))
        bound = 1.0 / math.sqrt(cfg.nodes)
        nn.init.uniform_(self.A, -bound, bound)

    def _drop(self, h):
        on = self.training or self.cfg.gating_dropout_mode == "released"
        return F.dropout(h, self.cfg.gating_dropout, training=on)

    def gate(self, x):
        """(B, E) expert weights of input (B, C, T, V)."""
        h = self._drop(x.reshape(x.shape[0], self.feature_size))
        h = F.elu(self.gating_layer0(h))
        h = F.elu(self.gating_layer1(self._drop(h)))
        return torch.softmax(self.gating_layer2(self._drop(h)), dim=1)

    def forward(self, x):
        w = self.gate(x)
        adjacency = torch.einsum("ne,etvw->ntvw", w, self.A)
        return torch.einsum("nctv,ntvw->nctw", x, adjacency).contiguous()


class GatedGraphLayer(nn.Module):
    """gcn -> 1x1 Conv2d + BN + Dropout, + residual (1x1 conv + BN when widths differ), PReLU
    (released: ``ST_GCNN_layer`` with names gcn, tcn.0/1, residual.0/1, prelu)."""

    def __init__(self, cfg: UMCVAEConfig, c_in: int, c_out: int):
        super().__init__()
        self.gcn = GatedGraphConv(cfg, c_in)
        self.tcn = nn.Sequential(nn.Conv2d(c_in, c_out, 1), nn.BatchNorm2d(c_out), nn.Dropout(cfg.gcn_dropout))
        self.residual = (nn.Sequential(nn.Conv2d(c_in, c_out, 1), nn.BatchNorm2d(c_out))
                         if c_in != c_out else nn.Identity())
        self.prelu = nn.PReLU()

    def forward(self, x):
        return self.prelu(self.tcn(self.gcn(x)) + self.residual(x))


def conv_gelu(channels: int, kernel: int, stride: int):
    return nn.Sequential(nn.Conv1d(channels, channels, kernel, stride=stride, padding=(kernel - 1) // 2,
                                   padding_mode="reflect"), nn.GELU())


class Encoder(nn.Module):
    """Returns mu, logvar (action-agnostic) and gamma, beta (action-aware)."""

    def __init__(self, cfg: UMCVAEConfig):
        super().__init__()
        self.cfg = cfg
        self.prelu = nn.PReLU()  # present (and counted) in the release, unused
        self.label_embedding = nn.Parameter(torch.randn(cfg.num_classes, cfg.feats))
        widths = (cfg.feats, *cfg.gcn_channels, cfg.feats)
        self.feats_embedding = nn.ModuleList(GatedGraphLayer(cfg, a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.tcn_layers_for_content = nn.ModuleList(conv_gelu(cfg.content_dim, k, 2) for k in cfg.content_kernels)
        self.tcn_layers_for_label = nn.ModuleList(conv_gelu(cfg.label_dim, cfg.label_kernel, 1)
                                                  for _ in range(cfg.label_layers))
        self.modulation = nn.Linear(cfg.label_dim * cfg.num_frames, 2 * cfg.latent_dim)
        self.mu = nn.Linear(cfg.content_dim, cfg.latent_dim)
        self.var = nn.Linear(cfg.content_dim, cfg.latent_dim)

    def content(self, x):
        """(B, rows, 6, T) -> (B, rows * 6)."""
        h = x.reshape(x.shape[0], self.cfg.content_dim, x.shape[-1])
        for i, layer in enumerate(self.tcn_layers_for_content):
            if i == self.cfg.norm_before:  # each time step standardised across channels (no affine)
                h = F.layer_norm(h.transpose(1, 2), (h.shape[1],), eps=1e-5).transpose(1, 2)
            h = layer(h)
        return h.squeeze(2)

    def film(self, x, y):
        """(gamma, beta), each (B, latent), of ``x`` (B, rows, 6, T) and labels ``y`` (B,)."""
        b, _, _, t = x.shape
        nodes = x.permute(0, 2, 3, 1)                                      # (B, 6, T, rows)
        label = self.label_embedding[y][:, :, None, None].expand(b, self.cfg.feats, t, 1)
        h = torch.cat([nodes, label], dim=3)                               # (B, 6, T, rows + 1)
        for layer in self.feats_embedding:
            h = layer(h)
        h = h.permute(0, 1, 3, 2).reshape(b, self.cfg.label_dim, t)        # channel = c * V + v
        for layer in self.tcn_layers_for_label:
            h = layer(h)
        mod = self.modulation(h.reshape(b, -1))
        return mod[:, :self.cfg.latent_dim], mod[:, self.cfg.latent_dim:]

    def forward(self, x, y) -> dict:
        h = self.content(x)
        gamma, beta = self.film(x, y)
        return {"mu": self.mu(h), "logvar": self.var(h), "gamma": gamma, "beta": beta}


class Decoder(nn.Module):
    """(z, gamma, beta, mask) -> (B, rows, 6, T); no label input."""

    def __init__(self, cfg: UMCVAEConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.latent_dim
        self.Dropout = nn.Dropout(cfg.film_dropout)
        self.actionBiases = nn.Parameter(torch.randn(cfg.num_classes, d))  # released, unused
        self.sequence_pos_encoder = PositionalEncoding(d, cfg.pe_dropout, cfg.pe_max_len)
        self.gru = nn.GRU(d, d, num_layers=cfg.gru_layers, batch_first=True)
        self.feats_embedding = nn.Linear(d, d)
        self.final_layer = nn.Linear(d, cfg.content_dim)

    def forward(self, z, gamma, beta, mask):
        b, t = mask.shape
        zf = self.Dropout(gamma) * z + beta                                 # FiLM, no "+1"
        h = zf[:, None, :].expand(b, t, zf.shape[1]) + self.sequence_pos_encoder(t, b)
        h = self.final_layer(self.gru(self.feats_embedding(h))[0])         # (B, T, rows * 6)
        h = h * mask[..., None].to(h.dtype)
        return h.permute(0, 2, 1).reshape(b, self.cfg.rows, self.cfg.feats, t)


class PositionalEncoding(nn.Module):
    """Sinusoidal table ``pe`` (max_len, 1, d) (sin on even, cos on odd dims) + dropout."""

    def __init__(self, d: int, dropout: float, max_len: int):
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        pos = torch.arange(max_len, dtype=torch.float32)[:, None]
        freq = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
        pe = torch.zeros(max_len, d)
        pe[:, 0::2] = torch.sin(pos * freq)
        pe[:, 1::2] = torch.cos(pos * freq)
        self.register_buffer("pe", pe[:, None, :])

    def forward(self, t: int, b: int):
        """(B, T, d): the table's first T rows, through dropout (independently per sample)."""
        return self.dropout(self.pe[:t, 0][None].expand(b, t, self.pe.shape[-1]))


class UMCVAE(nn.Module):
    """Encoder + reparameterisation + decoder; :meth:`decode` generates from (z, gamma, beta)."""

    def __init__(self, cfg: UMCVAEConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)

    def forward(self, x, y, mask=None) -> dict:
        if x.shape[1:] != (self.cfg.rows, self.cfg.feats, self.cfg.num_frames):
            raise ValueError(f"UM-CVAE: x must be (B, {self.cfg.rows}, {self.cfg.feats}, {self.cfg.num_frames}), "
                             f"got {tuple(x.shape)}")
        if mask is None:
            mask = torch.ones(x.shape[0], x.shape[-1], dtype=torch.bool, device=x.device)
        out = self.encoder(x, y)
        std = torch.exp(0.5 * out["logvar"])
        out["z"] = out["mu"] + std * torch.randn_like(std)
        out["output"] = self.decoder(out["z"], out["gamma"], out["beta"], mask)
        return out

    def decode(self, z, gamma, beta, mask=None):
        if mask is None:
            mask = torch.ones(z.shape[0], self.cfg.num_frames, dtype=torch.bool, device=z.device)
        return self.decoder(z, gamma, beta, mask)


# -- parameters and the released layout ------------------------------------------------------------

def parameter_counts(model) -> dict[str, int]:
    """Trainable parameters: total, the four gating networks, and per top-level block."""
    blocks: dict[str, int] = {}
    gating = 0
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        parts = name.split(".")
        key = ".".join(parts[:2])
        blocks[key] = blocks.get(key, 0) + p.numel()
        if ".gcn.gating_layer" in name:
            gating += p.numel()
    return {"trainable": sum(blocks.values()), "gating": gating, **dict(sorted(blocks.items()))}


def released_state_dict(state: dict) -> dict:
    """A released UM-CVAE ``state_dict`` (``encoder.*``, ``decoder.*``, plus the SMPL layer's buffers
    under ``rotation2xyz.*``) restricted to this module's keys; load with ``strict=True``."""
    if "model" in state and isinstance(state["model"], dict):
        state = state["model"]
    return {k: v for k, v in state.items() if k.startswith(("encoder.", "decoder."))}


# -- the ACTOR representation at the model boundary (models_dsag_umcvae.md §1.5, §3.1) --------------

def to_actor_input(rot6d, translation) -> np.ndarray:
    """(J + 1, 6, T) float32 model input of tagged rotations ``rot6d`` (a :class:`Rot6D` (T, J, 6),
    any convention: converted to ROWS) and ``translation`` (T, 3) (the extra row (x, y, z, 0, 0, 0)).
    A bare array raises ``UntaggedSixDError``."""
    from stages.geometry.rotations import SixDConvention, require_rot6d

    rows = require_rot6d(rot6d).convert(SixDConvention.ROWS).data
    trans = np.asarray(translation, np.float64)
    if rows.ndim != 3 or trans.shape != (rows.shape[0], 3):
        raise ValueError(f"to_actor_input: rot6d must be (T, J, 6) and translation (T, 3), got "
                         f"{rows.shape} and {trans.shape}")
    trow = np.concatenate([trans, np.zeros_like(trans)], axis=1)[:, None]
    return np.ascontiguousarray(np.concatenate([rows, trow], axis=1).transpose(1, 2, 0), dtype=np.float32)


def from_actor_output(x: np.ndarray):
    """``(Rot6D (T, J, 6) in ROWS, translation (T, 3))`` of one model output (J + 1, 6, T)."""
    from stages.geometry.rotations import Rot6D, SixDConvention

    x = np.asarray(x)
    if x.ndim != 3 or x.shape[1] != 6:
        raise ValueError(f"from_actor_output: expected (J + 1, 6, T), got {x.shape}")
    per_frame = x.transpose(2, 0, 1)
    return Rot6D(np.ascontiguousarray(per_frame[:, :-1]), SixDConvention.ROWS), per_frame[:, -1, :3].copy()


# -- differentiable forward kinematics for rcxyz ------------------------------------------------------

def rot6d_rows_to_matrix(d):
    """torch (..., 6) PyTorch3D row 6D -> (..., 3, 3): Gram-Schmidt of rows a1 = d[:3], a2 = d[3:],
    stacked as rows (same as ``Rot6D(..., ROWS).to_matrix()``)."""
    b1 = F.normalize(d[..., :3], dim=-1)
    a2 = d[..., 3:]
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-2)


@dataclass(frozen=True)
class Skeleton:
    """Rest offsets (J, 3) and parents of the FK used by rcxyz and sampling."""

    offsets: np.ndarray = field(repr=False)
    parents: tuple[int, ...]


def default_skeleton() -> Skeleton:
    """SMPL-24 default rest skeleton (``stages.body.models.default_rest_offsets("smpl24")``); the
    released code uses the SMPL layer (mesh vertices or joints) instead."""
    from stages.body.models import SMPL24_PARENTS, default_rest_offsets

    return Skeleton(np.asarray(default_rest_offsets("smpl24"), np.float64), tuple(int(p) for p in SMPL24_PARENTS))


def actor_joints(x, skeleton: Skeleton, vertstrans: bool = False):
    """torch joints (B, T, J, 3) of model tensors ``x`` (B, J + 1, 6, T): root-relative FK of the row-6D
    rotations (as the ACTOR ``rotation2xyz`` for joint types: the root subtracted per frame), plus the
    translation row when ``vertstrans`` (ACTOR trains HumanAct12 with ``--no-vertstrans``)."""
    rot = rot6d_rows_to_matrix(x[:, :-1].permute(0, 3, 1, 2))          # (B, T, J, 3, 3)
    off = torch.as_tensor(skeleton.offsets, dtype=x.dtype, device=x.device)
    glob: list = [None] * len(skeleton.parents)
    pos: list = [None] * len(skeleton.parents)
    for j, p in enumerate(skeleton.parents):  # parents precede children in the SMPL tree
        if p < 0:
            glob[j] = rot[:, :, j]
            pos[j] = torch.zeros_like(rot[:, :, j, :, 0])
        else:
            glob[j] = glob[p] @ rot[:, :, j]
            pos[j] = pos[p] + (glob[p] @ off[j])
    joints = torch.stack(pos, dim=2)
    if vertstrans:
        joints = joints + x[:, -1, :3].permute(0, 2, 1)[:, :, None, :]
    return joints
