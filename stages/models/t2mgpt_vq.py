"""T2M-GPT motion VQ-VAE: 1-D conv encoder/decoder with dilated residual stacks and an EMA codebook
with dead-code reset (``QuantizeEMAReset``), shaped like the released Mael-zys/T2M-GPT model.

Architecture, quantizer rules and parameter counts: ``humanml3d_t2mgpt.md`` §5.3-5.4. Parameter and
buffer names follow the released ``HumanVQVAE`` state dict (``vqvae.encoder.model.0.weight``, ...,
``vqvae.quantizer.codebook``), so the official ``net_last.pth`` loads with :func:`load_released`.
The module never picks a device; move it with ``.to(device)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F


@dataclass(frozen=True)
class VQConfig:
    """VQ-VAE hyper-parameters; the defaults are the README configuration (``paper``)."""

    nb_code: int = 512
    code_dim: int = 512
    output_emb_width: int = 512
    width: int = 512
    down_t: int = 2
    stride_t: int = 2
    depth: int = 3
    dilation_growth_rate: int = 3
    input_dim: int = 263
    mu: float = 0.99
    activation: str = "relu"

    @property
    def frames_per_code(self) -> int:
        return self.stride_t ** self.down_t


VQ_PRESETS: dict[str, VQConfig] = {
    # 19,436,807 trainable parameters + a 512 x 512 codebook buffer (humanml3d_t2mgpt.md §5.3)
    "paper": VQConfig(),
    # trains on a CPU in minutes
    "tiny": VQConfig(nb_code=64, code_dim=64, output_emb_width=64, width=64, depth=2),
}

_ACTIVATIONS = {"relu": nn.ReLU, "silu": nn.SiLU, "gelu": nn.GELU}


def _activation(name: str) -> nn.Module:
    if name not in _ACTIVATIONS:
        raise ValueError(f"VQConfig.activation: unknown activation {name!r} (choose from {sorted(_ACTIVATIONS)})")
    return _ACTIVATIONS[name]()


class ResBlock1D(nn.Module):
    """Pre-activation residual unit: ``x + conv2(act(conv1(act(x))))``; conv1 is k3 dilated, conv2 k1."""

    def __init__(self, width: int, dilation: int, activation: str = "relu"):
        super().__init__()
        self.activation1 = _activation(activation)
        self.conv1 = nn.Conv1d(width, width, 3, 1, padding=dilation, dilation=dilation)
        self.activation2 = _activation(activation)
        self.conv2 = nn.Conv1d(width, width, 1, 1, 0)

    def forward(self, x: Tensor) -> Tensor:
        h = self.conv1(self.activation1(x))
        return x + self.conv2(self.activation2(h))


class DilatedResStack(nn.Module):
    """``depth`` residual units with dilations growth**(depth-1), ..., growth, 1 (9, 3, 1 at ``paper``).

    The released ``Resnet1D`` builds 1, 3, 9 and reverses them by default, and neither the encoder nor
    the decoder keeps the unreversed order (§5.3), so both use the descending order.
    """

    def __init__(self, width: int, depth: int, growth: int, activation: str):
        super().__init__()
        dilations = [growth ** d for d in reversed(range(depth))]
        self.model = nn.Sequential(*[ResBlock1D(width, d, activation) for d in dilations])

    def forward(self, x: Tensor) -> Tensor:
        return self.model(x)


class MotionEncoder(nn.Module):
    """(B, input_dim, T) -> (B, output_emb_width, T / stride_t**down_t), channels first."""

    def __init__(self, cfg: VQConfig):
        super().__init__()
        kernel, pad = cfg.stride_t * 2, cfg.stride_t // 2
        layers: list[nn.Module] = [nn.Conv1d(cfg.input_dim, cfg.width, 3, 1, 1), nn.ReLU()]
        for _ in range(cfg.down_t):
            layers.append(nn.Sequential(
                nn.Conv1d(cfg.width, cfg.width, kernel, cfg.stride_t, pad),
                DilatedResStack(cfg.width, cfg.depth, cfg.dilation_growth_rate, cfg.activation)))
        layers.append(nn.Conv1d(cfg.width, cfg.output_emb_width, 3, 1, 1))
        self.model = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.model(x)


class MotionDecoder(nn.Module):
    """(B, output_emb_width, n) -> (B, input_dim, n * 2**down_t); nearest-neighbour upsampling."""

    def __init__(self, cfg: VQConfig):
        super().__init__()
        layers: list[nn.Module] = [nn.Conv1d(cfg.output_emb_width, cfg.width, 3, 1, 1), nn.ReLU()]
        for _ in range(cfg.down_t):
            layers.append(nn.Sequential(
                DilatedResStack(cfg.width, cfg.depth, cfg.dilation_growth_rate, cfg.activation),
                nn.Upsample(scale_factor=2, mode="nearest"),
                nn.Conv1d(cfg.width, cfg.width, 3, 1, 1)))
        layers += [nn.Conv1d(cfg.width, cfg.width, 3, 1, 1), nn.ReLU(), nn.Conv1d(cfg.width, cfg.input_dim, 3, 1, 1)]
        self.model = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.model(x)


class QuantizeEMAReset(nn.Module):
    """Codebook quantizer with EMA centres and dead-code reset (humanml3d_t2mgpt.md §5.4).

    Training mode, per call: on the very first call the codebook becomes the first ``nb_code`` input
    vectors (tiled, plus N(0, (0.01/sqrt(code_dim))^2) noise, when there are fewer); each vector takes
    its nearest code (squared Euclidean distance); commitment loss = MSE(x, x_q) against the codebook
    *before* this call's update; then ``code_sum``/``code_count`` move by EMA (``mu``) and codes
    whose EMA count is below 1 are replaced by the batch's first vectors (their EMA sums are kept).
    The output passes gradients straight through (x + (x_q - x).detach()). Eval mode never updates.

    ``codebook`` is a state-dict buffer (as released); ``code_sum``, ``code_count`` and the
    initialised flag travel as the module's extra state (state-dict key ``..._extra_state``, one
    float tensor), so our own checkpoints resume exactly.
    """

    def __init__(self, nb_code: int, code_dim: int, mu: float = 0.99):
        super().__init__()
        self.nb_code, self.code_dim, self.mu = nb_code, code_dim, float(mu)
        self.initialised = False
        self.register_buffer("codebook", torch.zeros(nb_code, code_dim))
        self.register_buffer("code_sum", torch.zeros(nb_code, code_dim), persistent=False)
        self.register_buffer("code_count", torch.zeros(nb_code), persistent=False)

    # -- extra state (EMA statistics; not in the released checkpoints) ------------------------
    def get_extra_state(self) -> Tensor:
        """One tensor (nb_code, code_dim + 2): code_sum | code_count | initialised flag (1.0 or 0.0)."""
        flag = torch.full_like(self.code_count, 1.0 if self.initialised else 0.0)
        return torch.cat([self.code_sum, self.code_count[:, None], flag[:, None]], dim=1).detach().clone()

    def set_extra_state(self, state: Tensor) -> None:
        if not isinstance(state, Tensor) or tuple(state.shape) != (self.nb_code, self.code_dim + 2):
            shape = tuple(state.shape) if isinstance(state, Tensor) else type(state).__name__
            raise ValueError(f"quantizer extra state: expected ({self.nb_code}, {self.code_dim + 2}), got {shape}")
        with torch.no_grad():
            self.code_sum.copy_(state[:, : self.code_dim])
            self.code_count.copy_(state[:, self.code_dim])
        self.initialised = bool(state[0, self.code_dim + 1] > 0.5)

    def mark_initialised_from_codebook(self) -> None:
        """Treat the current codebook as initialised (code_sum = codebook, code_count = 1)."""
        with torch.no_grad():
            self.code_sum.copy_(self.codebook)
            self.code_count.fill_(1.0)
        self.initialised = True

    # -- helpers -------------------------------------------------------------------------------
    def _first_vectors(self, x: Tensor) -> Tensor:
        """The first ``nb_code`` rows of x, tiled with small Gaussian noise when x has fewer."""
        n = x.shape[0]
        if n >= self.nb_code:
            return x[: self.nb_code]
        tiled = x.repeat(math.ceil(self.nb_code / n), 1)
        tiled = tiled + torch.randn_like(tiled) * (0.01 / math.sqrt(x.shape[1]))
        return tiled[: self.nb_code]

    def quantize(self, x: Tensor) -> Tensor:
        """(N, code_dim) -> (N,) int64 nearest-code ids."""
        cb = self.codebook
        dist = (x * x).sum(-1, keepdim=True) - 2.0 * (x @ cb.t()) + (cb * cb).sum(-1)[None, :]
        return dist.argmin(dim=-1)

    def dequantize(self, idx: Tensor) -> Tensor:
        return F.embedding(idx, self.codebook)

    def _perplexity(self, counts: Tensor) -> Tensor:
        prob = counts / counts.sum()
        return torch.exp(-(prob * torch.log(prob + 1e-7)).sum())

    @torch.no_grad()
    def _update(self, x: Tensor, idx: Tensor) -> Tensor:
        counts = torch.bincount(idx, minlength=self.nb_code).to(x.dtype)
        onehot = F.one_hot(idx, self.nb_code).to(x.dtype)             # (N, K); a matmul keeps it deterministic on GPUs
        sums = onehot.t() @ x
        replacement = self._first_vectors(x)
        self.code_sum.mul_(self.mu).add_(sums, alpha=1.0 - self.mu)
        self.code_count.mul_(self.mu).add_(counts, alpha=1.0 - self.mu)
        alive = (self.code_count >= 1.0)[:, None]
        self.codebook.copy_(torch.where(alive, self.code_sum / self.code_count[:, None], replacement))
        return self._perplexity(counts)

    def forward(self, z: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """z (B, code_dim, T) -> (z_q (B, code_dim, T), commit_loss, perplexity)."""
        b, c, t = z.shape
        x = z.permute(0, 2, 1).reshape(-1, c)
        if self.training and not self.initialised:
            with torch.no_grad():
                self.codebook.copy_(self._first_vectors(x.detach()))
            self.mark_initialised_from_codebook()
        idx = self.quantize(x.detach())
        x_q = self.dequantize(idx)                                    # pre-update codebook
        if self.training:
            perplexity = self._update(x.detach(), idx)
        else:
            perplexity = self._perplexity(torch.bincount(idx, minlength=self.nb_code).to(x.dtype))
        commit = F.mse_loss(x, x_q.detach())
        x_st = x + (x_q - x).detach()
        return x_st.view(b, t, c).permute(0, 2, 1).contiguous(), commit, perplexity


class _VQCore(nn.Module):
    """Encoder, quantizer and decoder under the released ``VQVAE_251`` names."""

    def __init__(self, cfg: VQConfig):
        super().__init__()
        if cfg.output_emb_width != cfg.code_dim:
            raise ValueError(f"VQConfig: output_emb_width ({cfg.output_emb_width}) must equal "
                             f"code_dim ({cfg.code_dim})")
        if cfg.stride_t != 2:
            raise ValueError(f"VQConfig: stride_t must be 2 (the decoder upsamples by 2), got {cfg.stride_t}")
        self.encoder = MotionEncoder(cfg)
        self.decoder = MotionDecoder(cfg)
        self.quantizer = QuantizeEMAReset(cfg.nb_code, cfg.code_dim, cfg.mu)


class VQVAE(nn.Module):
    """T2M-GPT motion VQ-VAE; state-dict names equal the released ``HumanVQVAE`` (prefix ``vqvae.``)."""

    def __init__(self, cfg: VQConfig = VQConfig()):
        super().__init__()
        self.cfg = cfg
        self.vqvae = _VQCore(cfg)

    @property
    def encoder(self) -> MotionEncoder:
        return self.vqvae.encoder

    @property
    def decoder(self) -> MotionDecoder:
        return self.vqvae.decoder

    @property
    def quantizer(self) -> QuantizeEMAReset:
        return self.vqvae.quantizer

    def _check(self, x: Tensor) -> None:
        if x.ndim != 3 or x.shape[-1] != self.cfg.input_dim:
            raise ValueError(f"VQVAE: expected motion (B, T, {self.cfg.input_dim}), got {tuple(x.shape)}")
        if x.shape[1] < self.cfg.frames_per_code:
            raise ValueError(f"VQVAE: {x.shape[1]} frames is fewer than one code ({self.cfg.frames_per_code} frames)")

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """x (B, T, input_dim) -> (x_out (B, 4 * (T // 4), input_dim), commit_loss, perplexity)."""
        self._check(x)
        z = self.encoder(x.permute(0, 2, 1).float())
        z_q, commit, perplexity = self.quantizer(z)
        return self.decoder(z_q).permute(0, 2, 1), commit, perplexity

    def encode(self, x: Tensor) -> Tensor:
        """(B, T, input_dim) -> (B, T // 4) int64 codes; never updates the codebook."""
        self._check(x)
        with torch.no_grad():
            z = self.encoder(x.permute(0, 2, 1).float())
            b, c, n = z.shape
            return self.quantizer.quantize(z.permute(0, 2, 1).reshape(-1, c)).view(b, n)

    def decode(self, codes: Tensor) -> Tensor:
        """(B, n) int codes -> (B, 4n, input_dim) motion features."""
        if codes.ndim != 2:
            raise ValueError(f"VQVAE.decode: expected codes (B, n), got {tuple(codes.shape)}")
        if codes.numel() and (int(codes.min()) < 0 or int(codes.max()) >= self.cfg.nb_code):
            raise ValueError(f"VQVAE.decode: code ids must lie in [0, {self.cfg.nb_code}), got "
                             f"{int(codes.min())}..{int(codes.max())}")
        z = self.quantizer.dequantize(codes.long()).permute(0, 2, 1)
        return self.decoder(z).permute(0, 2, 1)


def released_state_dict(checkpoint: dict[str, Any]) -> dict[str, Tensor]:
    """The model state dict inside an official T2M-GPT file (``{"net": ...}`` VQ, ``{"trans": ...}`` GPT)."""
    for key in ("net", "trans"):
        if key in checkpoint and isinstance(checkpoint[key], dict):
            return checkpoint[key]
    if checkpoint and all(isinstance(v, Tensor) for v in checkpoint.values()):
        return checkpoint
    raise ValueError("not a T2M-GPT checkpoint: expected a 'net' or 'trans' state dict, "
                     f"found keys {sorted(checkpoint)[:8]}")


def load_released(module: nn.Module, state_dict: dict[str, Tensor]) -> None:
    """Strictly load an official T2M-GPT state dict (names and shapes must match one to one).

    Every parameter and buffer of ``module`` must be in ``state_dict`` with the same shape, and
    nothing else may be there; only our extra state (the EMA statistics, absent from the released
    files) is exempt. For a VQ-VAE a state dict without the ``vqvae.`` prefix (``VQVAE_251``) is
    accepted too, and the loaded codebook becomes the EMA starting point (code_sum = codebook,
    code_count = 1) instead of being re-initialised from the next training batch as the reference would.
    """
    expected = {k: tuple(v.shape) for k, v in module.state_dict().items() if not k.endswith("_extra_state")}
    given = dict(state_dict)
    if isinstance(module, VQVAE) and given and not any(k.startswith("vqvae.") for k in given):
        given = {f"vqvae.{k}": v for k, v in given.items()}
    missing = sorted(set(expected) - set(given))
    unexpected = sorted(set(given) - set(expected))
    wrong = sorted(k for k in set(expected) & set(given) if tuple(given[k].shape) != expected[k])
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[:3]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {unexpected[:3]})")
        if wrong:
            parts.append("shape mismatch: " + ", ".join(
                f"{k} {tuple(given[k].shape)} != {expected[k]}" for k in wrong[:3]))
        raise ValueError(f"released checkpoint does not fit {type(module).__name__}: " + "; ".join(parts))
    result = module.load_state_dict(given, strict=False)
    leftover = [k for k in result.missing_keys if not k.endswith("_extra_state")]
    if leftover or result.unexpected_keys:  # pragma: no cover - guarded by the checks above
        raise ValueError(f"released checkpoint: could not load {leftover + list(result.unexpected_keys)}")
    for sub in module.modules():
        if isinstance(sub, QuantizeEMAReset):
            sub.mark_initialised_from_codebook()
