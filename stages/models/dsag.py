"""DSAG (WACV 2023): a conditional VAE over two-person, 52-joint 6D motion with a GMM prior.

Written from the notes ``models_dsag_umcvae.md`` §2 (own code). Parameter **names and shapes** follow
the released ``skelemoa/dsag`` ``model.py`` so that its checkpoints load with ``load_state_dict``;
:func:`released_parameter_count` documents the count.

Layout (T = 64 frames, P = 2 persons; body grid R = 22 P rows, hand grid H = 30 P rows, 6 columns):

* ST-block = 3x3 "spatial" conv over the (joint-row x 6D-component) grid of each frame (1 channel),
  a (3, 1) conv along time with the grid rows as channels, 1x1 convs with **frames as channels**
  that shrink the number of time steps, and causal multi-head temporal self-attention with a gated
  residual ``gamma * proj + input`` (gamma starts at 0).
* Body encoder: (T, R, 6) -> (R-2, 4) -> T-2 steps -> T/2 -> T/4 tokens of (R-2)*4 -> attention ->
  (R-4, 2) -> T/4-2 -> T/8 -> T/16 tokens of (R-4)*2 -> attention (320 numbers for P = 2).
  Hand encoder: the same on the H x 6 grid (448 numbers).
* Side encoders (Conv1d k=1, frames as channels T -> T/16, then Linear): root (3P per frame) -> 20,
  wrists (6P) -> 10, length code (1) -> 4.
* Latent: Linear(body + hand + 20 + 10 + 4 + 6 (view rot) + classes) -> 2 x latent (mean,
  variance = softplus + 1e-8). Prior: uniform mixture of ``components`` diagonal Gaussians,
  learnable ``z_pre`` (1, 2K, latent). KL = one-sample Monte-Carlo mean(log q - log p).
* Decoder: Linear(latent + 6 + classes) -> hidden = body + hand, split; length decoder (all
  hidden), root decoder (body part), body and hand decoders mirroring the encoders.

6D: the model reads and writes DSAG's **interleaved columns** (``SixDConvention.INTERLEAVED_COLUMNS``,
``R[..., :, :2].reshape(6)``). Convert at the boundary with :func:`to_model_rot6d` and
:func:`from_model_rot6d`.

Flaws kept for checkpoint compatibility (§2.2): ``BasicBlock`` creates ``bn1``/``bn2`` but does not use
them; every attention has an unused ``layer_norm``; ``encoder_attn0`` is never called; the body
"spatial" conv crosses the person boundary.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# Released count of skelemoa/dsag Model(num_class=120, latent_dim=768, components=120) (task brief,
# checked by tests/test_dsag_model.py against our module).
RELEASED_TRAINABLE = 3_559_385
RELEASED_UNUSED = 88_401


@dataclass(frozen=True)
class DSAGConfig:
    num_classes: int = 120
    latent_dim: int = 768
    components: int = 120
    frames: int = 64
    persons: int = 2
    body_joints: int = 22
    hand_joints: int = 30
    heads: int = 3

    @property
    def joints(self) -> int:
        return self.body_joints + self.hand_joints


DSAG_PRESETS: dict[str, DSAGConfig] = {
    "paper": DSAGConfig(),  # pose.py: latent_dim 768, num_class 120, Model(components=120)
    "tiny": DSAGConfig(num_classes=8, latent_dim=32, components=8),
}


def _time_steps(frames: int) -> dict[str, int]:
    """The time lengths of the ST-blocks (T = 64: 62, 32, 16, 14, 8, 4)."""
    if frames % 16 or frames < 32:
        raise ValueError(f"DSAG needs frames divisible by 16 and >= 32, got {frames}")
    return {"t1": frames - 2, "t2": frames // 2, "t3": frames // 4, "t4": frames // 4 - 2,
            "t5": frames // 8, "t6": frames // 16}


# -- building blocks ----------------------------------------------------------------------------------

def _swish(x):
    import torch

    return x * torch.sigmoid(x)


def _modules():
    """The torch module classes (defined lazily so that importing this file stays light)."""
    global _CLASSES
    if _CLASSES is not None:
        return _CLASSES
    import torch
    from torch import nn

    class BasicBlock(nn.Module):
        """conv(k) -> swish -> conv(1x1) -> swish, plus shortcut conv(k) + BN, then swish.
        ``bn1``/``bn2`` exist (released names) but are not applied, as released."""

        def __init__(self, cin: int, cout: int, k=1, transpose: bool = False):
            super().__init__()
            conv = nn.ConvTranspose2d if transpose else nn.Conv2d
            self.transpose = transpose
            self.conv1 = conv(cin, cout, kernel_size=k)
            self.bn1 = nn.BatchNorm2d(cout)
            self.conv2 = conv(cout, cout, kernel_size=1)
            self.bn2 = nn.BatchNorm2d(cout)
            self.shortcut = nn.Sequential()
            self.shortcut.add_module("conv", conv(cin, cout, kernel_size=k))
            self.shortcut.add_module("bn", nn.BatchNorm2d(cout))

        def forward(self, x):
            if self.transpose:  # BasicBlockTranspose does use its BNs
                y = _swish(self.bn2(self.conv2(_swish(self.bn1(self.conv1(x))))))
            else:
                y = _swish(self.conv2(_swish(self.conv1(x))))
            return _swish(y + self.shortcut(x))

    class TemporalAttention(nn.Module):
        """Causal multi-head self-attention over time tokens with a SAGAN gate:
        ``gamma * linear2(attn) + x``. Head width ``d // heads``."""

        def __init__(self, dim: int, heads: int = 3):
            super().__init__()
            self.heads, self.width = heads, dim // heads
            inner = heads * self.width
            std = float(np.sqrt(2.0 / (dim + self.width)))
            self.w_q, self.w_k, self.w_v = (nn.Linear(dim, inner) for _ in range(3))
            for lin in (self.w_q, self.w_k, self.w_v):
                nn.init.normal_(lin.weight, 0.0, std)
            self.linear2 = nn.Linear(inner, dim)
            self.layer_norm = nn.LayerNorm(dim)  # created, unused (as released)
            self.gamma = nn.Parameter(torch.zeros(1))

        def forward(self, x):
            b, n, _ = x.shape
            q, k, v = (w(x).view(b, n, self.heads, self.width) for w in (self.w_q, self.w_k, self.w_v))
            scores = torch.einsum("bqhd,bkhd->bhqk", q, k) / self.width ** 0.5
            future = torch.ones(n, n, dtype=torch.bool, device=x.device).triu(1)
            att = scores.masked_fill(future, float("-inf")).softmax(-1)
            out = torch.einsum("bhqk,bkhd->bqhd", att, v).reshape(b, n, -1)
            return self.gamma * self.linear2(out) + x

    def side_encoder(frames: int):
        return [nn.Conv1d(frames // 2 ** i, frames // 2 ** (i + 1), 1) for i in range(4)]

    def side_decoder(frames: int):
        return [nn.Conv1d(frames // 2 ** (4 - i), frames // 2 ** (3 - i), 1) for i in range(4)]

    class DSAG(nn.Module):
        """The DSAG CVAE; attribute names are those of the released ``Model``."""

        def __init__(self, cfg: DSAGConfig):
            super().__init__()
            self.cfg = cfg
            t = _time_steps(cfg.frames)
            self.t = t
            P, h = cfg.persons, cfg.heads
            R, H = cfg.body_joints * P, cfg.hand_joints * P
            self.R, self.H = R, H
            self.body_dim = t["t6"] * (R - 4) * 2
            self.hand_dim = t["t6"] * (H - 4) * 2
            self.hidden_dim = self.body_dim + self.hand_dim
            B = BasicBlock
            # body encoder
            self.encoder1, self.encoder2 = B(1, 1, 3), B(1, 1, 3)
            self.encoder1_hand, self.encoder2_hand = B(1, 1, 3), B(1, 1, 3)
            # never called by the released forward; kept so its checkpoints load
            self.encoder_attn0 = TemporalAttention(144, h)
            self.encoder_attn1 = TemporalAttention((R - 2) * 4, h)
            self.encoder_attn2 = TemporalAttention((R - 4) * 2, h)
            self.encoder_attn1_hand = TemporalAttention((H - 2) * 4, h)
            self.encoder_attn2_hand = TemporalAttention((H - 4) * 2, h)
            self.encode_t, self.encode_t0 = B(t["t1"], t["t2"]), B(t["t2"], t["t3"])
            self.encode_t1, self.encode_t2 = B(t["t4"], t["t5"]), B(t["t5"], t["t6"])
            self.encode_s1, self.encode_s2 = B(R - 2, R - 2, (3, 1)), B(R - 4, R - 4, (3, 1))
            self.encode_t1_hand, self.encode_t2_hand = B(t["t1"], t["t2"]), B(t["t2"], t["t3"])
            self.encode_t1_hand1, self.encode_t2_hand1 = B(t["t4"], t["t5"]), B(t["t5"], t["t6"])
            self.encode_hand_s1, self.encode_hand_s2 = B(H - 2, H - 2, (3, 1)), B(H - 4, H - 4, (3, 1))
            # decoders
            self.conv1, self.conv2, self.conv3, self.conv4 = (B(1, 1) for _ in range(4))
            self.decode_t, self.decode_t1 = B(t["t6"], t["t5"]), B(t["t5"], t["t4"])
            self.decode_t2, self.decode_t3 = B(t["t3"], t["t2"]), B(t["t2"], t["t1"])
            self.decode_t_hand, self.decode_t1_hand = B(t["t6"], t["t5"]), B(t["t5"], t["t4"])
            self.decode_t_hand1, self.decode_t1_hand1 = B(t["t3"], t["t2"]), B(t["t2"], t["t1"])
            self.decoder_attn1 = TemporalAttention((R - 4) * 2, h)
            self.decoder_attn2 = TemporalAttention((R - 2) * 4, h)
            self.decoder_attn1_hand = TemporalAttention((H - 4) * 2, h)
            self.decoder_attn2_hand = TemporalAttention((H - 2) * 4, h)
            self.decoder = nn.Linear((R - 4) * 2, (R - 2) * 4)
            self.decoder1 = nn.Linear((R - 2) * 4, R * 6)
            self.decoder_hand = nn.Linear((H - 4) * 2, (H - 2) * 4)
            self.decoder_hand1 = nn.Linear((H - 2) * 4, H * 6)
            self.decode_s1 = B(R - 4, R - 4, (3, 1), transpose=True)
            self.decode_s2 = B(R - 2, R - 2, (3, 1), transpose=True)
            self.decode_s1_hand = B(H - 4, H - 4, (3, 1), transpose=True)
            self.decode_s2_hand = B(H - 2, H - 2, (3, 1), transpose=True)
            # root decoder (from the body part of the hidden vector)
            self.root1, self.root2, self.root3, self.root4 = side_decoder(cfg.frames)
            self.root5 = nn.Linear(self.body_dim // t["t6"], 3 * P)
            # root, length-code and wrist encoders
            self.r_encoder0, self.r_encoder1, self.r_encoder2, self.r_encoder3 = side_encoder(cfg.frames)
            self.r_encoder4 = nn.Linear(t["t6"] * 3 * P, 20)
            self.seq_encoder0, self.seq_encoder1, self.seq_encoder2, self.seq_encoder3 = side_encoder(cfg.frames)
            self.seq_encoder4 = nn.Linear(t["t6"], 4)
            self.seq_decoder1 = nn.Linear(self.hidden_dim, t["t6"])
            self.seq_decoder2, self.seq_decoder3, self.seq_decoder4, self.seq_decoder5 = side_decoder(cfg.frames)
            self.wrist_encoder0, self.wrist_encoder1, self.wrist_encoder2, self.wrist_encoder3 = \
                side_encoder(cfg.frames)
            self.wrist_encoder4 = nn.Linear(t["t6"] * 6 * P, 10)
            cond = 6 + cfg.num_classes
            self.hidden2latent = nn.Linear(self.hidden_dim + 20 + 10 + 4 + cond, 2 * cfg.latent_dim)
            self.latent2hidden = nn.Linear(cfg.latent_dim + cond, self.hidden_dim)
            K = cfg.components
            self.z_pre = nn.Parameter(torch.randn(1, 2 * K, cfg.latent_dim) / np.sqrt(K * cfg.latent_dim))
            self.pi = nn.Parameter(torch.ones(K) / K, requires_grad=False)  # uniform weights (frozen)

        # -- encoders ---------------------------------------------------------------------------
        def _st_encode(self, x, rows: int, s1, t_a, t_b, attn1, conv2, s2, t_c, t_d, attn2, conv1):
            """Two ST-blocks on (N, T, rows*6) -> (N, T/16, (rows-4)*2)."""
            n, T = x.shape[:2]
            t = self.t
            y = conv1(x.reshape(n * T, 1, rows, 6)).reshape(n, T, rows - 2, 4)
            y = s1(y.transpose(1, 2)).transpose(1, 2)              # (n, T-2, rows-2, 4)
            y = t_b(t_a(y)).reshape(n, t["t3"], -1)                 # frames as channels
            y = attn1(y)
            y = conv2(y.reshape(n * t["t3"], 1, rows - 2, 4)).reshape(n, t["t3"], rows - 4, 2)
            y = s2(y.transpose(1, 2)).transpose(1, 2)              # (n, T/4-2, rows-4, 2)
            y = t_d(t_c(y)).reshape(n, t["t6"], -1)
            return attn2(y)

        def encode_body(self, body):
            return self._st_encode(body, self.R, self.encode_s1, self.encode_t, self.encode_t0,
                                   self.encoder_attn1, self.encoder2, self.encode_s2, self.encode_t1,
                                   self.encode_t2, self.encoder_attn2, self.encoder1)

        def encode_hand(self, hand):
            return self._st_encode(hand, self.H, self.encode_hand_s1, self.encode_t1_hand, self.encode_t2_hand,
                                   self.encoder_attn1_hand, self.encoder2_hand, self.encode_hand_s2,
                                   self.encode_t1_hand1, self.encode_t2_hand1, self.encoder_attn2_hand,
                                   self.encoder1_hand)

        @staticmethod
        def _side(x, convs, head, act):
            for c in convs:
                x = act(c(x))
            return head(x.reshape(x.shape[0], -1))

        def encode_root(self, root):
            return self._side(root, (self.r_encoder0, self.r_encoder1, self.r_encoder2, self.r_encoder3),
                              self.r_encoder4, _swish)

        def encode_wrists(self, wrists):
            return self._side(wrists, (self.wrist_encoder0, self.wrist_encoder1, self.wrist_encoder2,
                                       self.wrist_encoder3), self.wrist_encoder4, _swish)

        def encode_length(self, code):
            relu = torch.relu
            return relu(self._side(code, (self.seq_encoder0, self.seq_encoder1, self.seq_encoder2,
                                          self.seq_encoder3), self.seq_encoder4, relu))

        # -- decoders ---------------------------------------------------------------------------
        def _st_decode(self, z, rows: int, attn1, t_a, t_b, s1, conv_a, lin_a, attn2, t_c, t_d, s2, conv_b, lin_b):
            n = z.shape[0]
            t, T = self.t, self.cfg.frames
            y = attn1(z).reshape(n, t["t6"], rows - 4, 2)
            y = t_b(t_a(y))                                         # (n, T/4-2, rows-4, 2)
            y = s1(y.transpose(1, 2)).transpose(1, 2)              # (n, T/4, rows-4, 2)
            y = conv_a(y.reshape(n * t["t3"], 1, rows - 4, 2)).reshape(n, t["t3"], -1)
            y = attn2(lin_a(y)).reshape(n, t["t3"], rows - 2, 4)
            y = t_d(t_c(y))                                         # (n, T-2, rows-2, 4)
            y = s2(y.transpose(1, 2)).transpose(1, 2)              # (n, T, rows-2, 4)
            y = conv_b(y.reshape(n * T, 1, rows - 2, 4)).reshape(n, T, -1)
            return lin_b(y)

        def decode_body(self, z_body):
            return self._st_decode(z_body, self.R, self.decoder_attn1, self.decode_t, self.decode_t1,
                                   self.decode_s1, self.conv1, self.decoder, self.decoder_attn2, self.decode_t2,
                                   self.decode_t3, self.decode_s2, self.conv2, self.decoder1)

        def decode_hand(self, z_hand):
            return self._st_decode(z_hand, self.H, self.decoder_attn1_hand, self.decode_t_hand,
                                   self.decode_t1_hand, self.decode_s1_hand, self.conv3, self.decoder_hand,
                                   self.decoder_attn2_hand, self.decode_t_hand1, self.decode_t1_hand1,
                                   self.decode_s2_hand, self.conv4, self.decoder_hand1)

        def decode_root(self, z_body):
            y = z_body.reshape(z_body.shape[0], self.t["t6"], -1)
            for c in (self.root1, self.root2, self.root3, self.root4):
                y = _swish(c(y))
            return self.root5(y)

        def decode_length(self, hidden):
            y = torch.relu(self.seq_decoder1(hidden)).unsqueeze(-1)
            for c in (self.seq_decoder2, self.seq_decoder3, self.seq_decoder4):
                y = torch.relu(c(y))
            return torch.sigmoid(self.seq_decoder5(y))

        # -- latent -----------------------------------------------------------------------------
        def prior(self):
            """GMM means and variances, each (1, K, latent)."""
            return gaussian_parameters(self.z_pre, dim=1)

        def decode(self, z, rot, y_onehot) -> dict:
            """Decoder outputs from latent ``z`` (N, latent), view ``rot`` (N, 6), one-hot (N, C)."""
            cfg, n = self.cfg, z.shape[0]
            hidden = self.latent2hidden(torch.cat([z, rot, y_onehot], 1))
            body, hand = hidden[:, :self.body_dim], hidden[:, self.body_dim:]
            T, P = cfg.frames, cfg.persons
            return {
                "body6d": self.decode_body(body.reshape(n, self.t["t6"], -1)).reshape(n, T, P, cfg.body_joints, 6),
                "hand6d": self.decode_hand(hand.reshape(n, self.t["t6"], -1)).reshape(n, T, P, cfg.hand_joints, 6),
                "root": self.decode_root(body), "length_code": self.decode_length(hidden)}

        def forward(self, body6d, hand6d, y_onehot, rot, root, length_code, wrists) -> dict:
            """Interleaved-column 6D ``body6d`` (N, T, P*22*6), ``hand6d`` (N, T, P*30*6), one-hot
            (N, C), view ``rot`` (N, 6), ``root`` (N, T, 3P), ``length_code`` (N, T, 1), ``wrists``
            (N, T, 6P) -> ``body6d`` (N, T, P, 22, 6), ``hand6d``, ``root`` (N, T, 3P),
            ``length_code`` (N, T, 1), ``kl`` (scalar), ``z`` (N, latent)."""
            n = body6d.shape[0]
            feats = torch.cat([self.encode_body(body6d).reshape(n, -1), self.encode_hand(hand6d).reshape(n, -1),
                               self.encode_root(root), self.encode_wrists(wrists), self.encode_length(length_code),
                               rot, y_onehot], 1)
            mean, var = gaussian_parameters(self.hidden2latent(feats), dim=1)
            z = mean + var.sqrt() * torch.randn_like(mean)
            pm, pv = self.prior()
            kl = (log_normal(z, mean, var) - log_normal_mixture(z, pm, pv)).mean()
            return {**self.decode(z, rot, y_onehot), "kl": kl, "z": z}

        @torch.no_grad()
        def sample_latent(self, n: int, generator=None):
            """``n`` latents: a uniformly drawn mixture component k, then z ~ N(mu_k, var_k)."""
            pm, pv = self.prior()
            k = torch.randint(0, self.cfg.components, (n,), generator=generator, device=pm.device)
            eps = torch.randn(n, self.cfg.latent_dim, generator=generator, device=pm.device)
            return pm[0, k] + pv[0, k].sqrt() * eps

    _CLASSES = {"BasicBlock": BasicBlock, "TemporalAttention": TemporalAttention, "DSAG": DSAG}
    return _CLASSES


_CLASSES = None


def build_dsag(cfg: DSAGConfig | str = "paper"):
    """A DSAG module for a config or preset name."""
    if isinstance(cfg, str):
        if cfg not in DSAG_PRESETS:
            raise ValueError(f"unknown DSAG preset {cfg!r}; known: {', '.join(DSAG_PRESETS)}")
        cfg = DSAG_PRESETS[cfg]
    return _modules()["DSAG"](cfg)


def build_for_summary(preset: str):
    """Builder for ``stages.models.summary.MODELS["dsag"]``: (module, config)."""
    cfg = DSAG_PRESETS[preset]
    return build_dsag(cfg), cfg


def config_from_dict(d: dict) -> DSAGConfig:
    names = {f.name for f in dataclasses.fields(DSAGConfig)}
    return DSAGConfig(**{k: v for k, v in d.items() if k in names})


# -- Gaussian helpers ----------------------------------------------------------------------------------

def gaussian_parameters(h, dim: int = -1):
    """Split ``h`` in halves along ``dim``: mean, variance = softplus(second half) + 1e-8."""
    import torch.nn.functional as F

    m, raw = h.split(h.shape[dim] // 2, dim=dim)
    return m, F.softplus(raw) + 1e-8


def log_normal(x, m, v):
    """log N(x; m, diag v), summed over the last dim."""
    import math

    return -0.5 * (x.shape[-1] * math.log(2 * math.pi) + v.log().sum(-1) + ((x - m) ** 2 / v).sum(-1))


def log_normal_mixture(z, m, v):
    """log of the uniform mixture of N(m_k, v_k) at ``z`` (N, D); ``m``, ``v`` (1 or N, K, D)."""
    import math

    return log_normal(z.unsqueeze(1), m, v).logsumexp(1) - math.log(m.shape[1])


# -- 6D at the model boundary, torch FK -----------------------------------------------------------------

def to_model_rot6d(rot6d) -> np.ndarray:
    """A tagged :class:`~stages.geometry.rotations.Rot6D` in any convention -> the model's interleaved-column
    array (float32). A bare array is refused (``UntaggedSixDError``)."""
    from stages.geometry.rotations import SixDConvention, require_rot6d

    return require_rot6d(rot6d).convert(SixDConvention.INTERLEAVED_COLUMNS).data.astype(np.float32)


def from_model_rot6d(data) -> "object":
    """A model output array (..., 6) -> ``Rot6D`` tagged ``INTERLEAVED_COLUMNS``."""
    from stages.geometry.rotations import Rot6D, SixDConvention

    return Rot6D(np.asarray(data), SixDConvention.INTERLEAVED_COLUMNS)


def rot6d_to_matrix_torch(d):
    """Interleaved-column 6D (..., 6) -> rotation matrices (..., 3, 3) (Gram-Schmidt on columns,
    as DSAG's ``rot6d_to_rotmat``; differentiable)."""
    import torch
    import torch.nn.functional as F

    block = d.reshape(*d.shape[:-1], 3, 2)
    b1 = F.normalize(block[..., 0], dim=-1)
    a2 = block[..., 1]
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


def fk_torch(rotations, rest_joints, parents):
    """Joint positions (..., J, 3) from local rotations (..., J, 3, 3) and a rest skeleton given as
    joint positions (..., J, 3) (DSAG's ``mean_pose``; broadcast). Same convention as
    :func:`stages.geometry.kinematics.forward_kinematics` with ``offsets_from_joints``; no root translation."""
    import torch

    from stages.geometry.kinematics import topological_order

    order = topological_order(parents)
    shape = torch.broadcast_shapes(rotations.shape[:-3], rest_joints.shape[:-2])
    rot = rotations.expand(*shape, *rotations.shape[-3:])
    rest = rest_joints.expand(*shape, *rest_joints.shape[-2:])
    glob: list = [None] * len(order)
    pos: list = [None] * len(order)
    for j in order:
        p = int(parents[j])
        if p < 0:
            glob[j], pos[j] = rot[..., j, :, :], rest[..., j, :]
        else:
            off = rest[..., j, :] - rest[..., p, :]
            glob[j] = glob[p] @ rot[..., j, :, :]
            pos[j] = pos[p] + (glob[p] @ off.unsqueeze(-1)).squeeze(-1)
    return torch.stack(pos, dim=-2)


def length_from_code(code, threshold: float = 0.975) -> np.ndarray:
    """Sequence length(s) from a length code (..., T[, 1]): the number of steps with code <= threshold
    (``visualization.ipynb``, §2.4); at least 1."""
    c = np.asarray(code, np.float64)
    if c.ndim and c.shape[-1] == 1:
        c = c[..., 0]
    return np.maximum((c <= threshold).sum(-1), 1)


# -- parameter accounting ------------------------------------------------------------------------------

def parameter_counts(model) -> dict:
    """Trainable, frozen and never-used-in-forward trainable parameter counts of a DSAG module."""
    unused = 0
    for name, p in model.named_parameters():
        if p.requires_grad and _is_unused(name):
            unused += p.numel()
    return {"trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
            "frozen": sum(p.numel() for p in model.parameters() if not p.requires_grad),
            "unused": unused}


def _is_unused(name: str) -> bool:
    parts = name.split(".")
    if parts[0] == "encoder_attn0" or "layer_norm" in parts:
        return True
    # BasicBlock (not the transposed ones) skips bn1/bn2
    return len(parts) == 3 and parts[1] in ("bn1", "bn2") and not parts[0].startswith("decode_s")
