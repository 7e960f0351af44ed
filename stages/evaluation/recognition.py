"""The action-recognition feature extractor of the action-conditioned metrics (docs/evaluation.md).

In the style of Action2Motion's / ACTOR's ``MotionDiscriminator`` (models_dsag_umcvae.md §6.1): a
2-layer GRU (hidden 128) over the joint coordinates of each frame, the GRU output at the **last valid
frame** of each sequence (ACTOR's change; Action2Motion took the last step), Linear(128 -> 30) and
tanh = the 30-d feature of FID / diversity / multimodality, Linear(30 -> C) = the classifier's
logits (accuracy). Module names (``recurrent``, ``linear1``, ``linear2``) are the released ones.

The released model draws its initial hidden state with ``torch.randn`` at every call, so its
features are stochastic. ``hidden_init`` chooses: ``"zeros"`` (deterministic, our default),
``"seeded"`` (normal draws from a ``torch.Generator``: the released statistics, reproducible for a
seed) or ``"random"`` (the released behaviour: the global RNG at every call).

Input (:func:`recognizer_input`): joint positions with the translation, persons flattened per frame,
shifted so that the root joint (joint 0) of the first person at frame 0 is at the origin
(Action2Motion's HumanAct12 loader moves the root of frame 0 to the origin). Real and generated clips
go through the same function.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

HIDDEN_INITS = ("zeros", "seeded", "random")
KIND = "recognizer"


def recognizer_input(joints: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(T, J, 3) or (T, P, J, 3) joints -> (T, P*J*3) float32 frames, the root joint of person 0 at
    frame 0 moved to the origin (computed in float64). ``valid`` (T, P) bool, optional: joints of
    absent persons (False) are set to 0 after the shift (DSAG pads a missing second person)."""
    a = np.asarray(joints, dtype=np.float64)
    if a.ndim == 3:
        a = a[:, None]
    if a.ndim != 4 or a.shape[-1] != 3 or a.shape[0] == 0 or a.shape[2] == 0:
        raise ValueError(f"recognizer input: joints must be (T, J, 3) or (T, P, J, 3) with T, J > 0, "
                         f"got shape {np.shape(joints)}")
    if not np.isfinite(a).all():
        raise ValueError(f"recognizer input: joints {np.shape(joints)} hold non-finite values")
    a = a - a[0, 0, 0]
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != a.shape[:2]:
            raise ValueError(f"recognizer input: valid mask {v.shape} does not match joints {a.shape[:2]}")
        a = np.where(v[..., None, None], a, 0.0)
    return a.reshape(a.shape[0], -1).astype(np.float32)


def _module():
    """The torch module class, built on first use (torch is imported only here)."""
    global MotionRecognizer
    if "MotionRecognizer" in globals():
        return MotionRecognizer
    import torch

    class MotionRecognizer(torch.nn.Module):
        """GRU over frames -> output at the last valid frame -> 30-d tanh feature -> class logits."""

        def __init__(self, input_size: int, num_classes: int, hidden: int = 128, layers: int = 2,
                     feature_dim: int = 30, hidden_init: str = "zeros"):
            super().__init__()
            if hidden_init not in HIDDEN_INITS:
                raise ValueError(f"hidden_init must be one of {HIDDEN_INITS}, not {hidden_init!r}")
            if input_size < 1 or num_classes < 1:
                raise ValueError(f"input_size and num_classes must be >= 1, got {input_size}, {num_classes}")
            self.config = {"input_size": int(input_size), "num_classes": int(num_classes), "hidden": int(hidden),
                           "layers": int(layers), "feature_dim": int(feature_dim), "hidden_init": hidden_init}
            self.hidden_init = hidden_init
            self.recurrent = torch.nn.GRU(input_size, hidden, layers, batch_first=True)
            self.linear1 = torch.nn.Linear(hidden, feature_dim)
            self.linear2 = torch.nn.Linear(feature_dim, num_classes)

        def initial_hidden(self, batch: int, generator=None, like=None):
            """(layers, batch, hidden) initial state for :attr:`hidden_init`."""
            g = self.recurrent
            shape = (g.num_layers, batch, g.hidden_size)
            dtype = like.dtype if like is not None else torch.float32
            if self.hidden_init == "zeros":
                return torch.zeros(shape, dtype=dtype, device=like.device if like is not None else None)
            if self.hidden_init == "seeded":
                if generator is None:
                    raise ValueError('hidden_init="seeded" needs a torch.Generator (forward(..., generator=))')
                h = torch.randn(shape, generator=generator, dtype=dtype, device=generator.device)
            else:  # "random": as released, the global RNG at every call
                h = torch.randn(shape, dtype=dtype)
            return h.to(like.device) if like is not None else h

        def forward(self, x, lengths, generator=None):
            """``x`` (B, T, F), ``lengths`` (B,) valid frames -> (features (B, 30), logits (B, C))."""
            if x.ndim != 3 or x.shape[-1] != self.config["input_size"]:
                raise ValueError(f"recognizer: input must be (B, T, {self.config['input_size']}), got {tuple(x.shape)}")
            lengths = torch.as_tensor(lengths, dtype=torch.long, device=x.device)
            if lengths.shape != (x.shape[0],) or bool((lengths < 1).any()) or bool((lengths > x.shape[1]).any()):
                raise ValueError(f"recognizer: lengths must be (B,) in 1..{x.shape[1]}, got {lengths.tolist()}")
            out, _ = self.recurrent(x, self.initial_hidden(x.shape[0], generator, like=x))
            last = out[torch.arange(x.shape[0], device=x.device), lengths - 1]  # the last valid frame
            features = torch.tanh(self.linear1(last))
            return features, self.linear2(features)

    MotionRecognizer.__qualname__ = "MotionRecognizer"  # picklable as stages.evaluation.recognition.MotionRecognizer
    return MotionRecognizer


def __getattr__(name: str) -> Any:  # ``from stages.evaluation.recognition import MotionRecognizer``
    if name == "MotionRecognizer":
        return _module()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def pad_batch(clips: list[np.ndarray]):
    """(B, T_max, F) float32 tensor padded with zeros after each clip, and the (B,) lengths."""
    import torch

    lengths = [int(c.shape[0]) for c in clips]
    x = np.zeros((len(clips), max(lengths), clips[0].shape[1]), np.float32)
    for i, c in enumerate(clips):
        x[i, :c.shape[0]] = c
    return torch.from_numpy(x), torch.tensor(lengths, dtype=torch.long)


def extract_features(model, clips: list[np.ndarray], batch_size: int = 64, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, 30) and logits (N, C), float64, of (T, F) clips in the given order: zero-padded
    batches of ``batch_size``, eval mode, no gradient. ``"seeded"`` draws each batch's initial state
    from one generator seeded with ``seed`` (so results depend on the seed and the batching);
    ``"zeros"`` and ``"seeded"`` are deterministic, ``"random"`` uses the global RNG."""
    import torch

    cfg = model.config
    feats = np.zeros((len(clips), cfg["feature_dim"]), np.float64)
    logits = np.zeros((len(clips), cfg["num_classes"]), np.float64)
    for i, c in enumerate(clips):
        if c.ndim != 2 or c.shape[1] != cfg["input_size"] or c.shape[0] == 0:
            raise ValueError(f"extract_features: clip {i} must be (T > 0, {cfg['input_size']}), got {c.shape}")
    gen = torch.Generator().manual_seed(int(seed)) if cfg["hidden_init"] == "seeded" else None
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for start in range(0, len(clips), batch_size):
                x, lengths = pad_batch([np.asarray(c, np.float32) for c in clips[start:start + batch_size]])
                device = next(model.parameters()).device
                f, lg = model(x.to(device), lengths.to(device), generator=gen)
                feats[start:start + len(lengths)] = f.double().cpu().numpy()
                logits[start:start + len(lengths)] = lg.double().cpu().numpy()
    finally:
        model.train(was_training)
    return feats, logits


# -- checkpoint records --------------------------------------------------------------------------

def recognizer_to_record(model, meta: dict[str, Any]) -> dict:
    """A CHECKPOINT record (``schemas.training``): the weights as npz bytes, ``meta`` plus the
    model configuration and ``kind = "recognizer"``."""
    from stages.training.records import state_to_record

    return state_to_record(dict(model.state_dict()), {**meta, **model.config, "kind": KIND})


def record_to_recognizer(record: dict):
    """The :class:`MotionRecognizer` of a record, in eval mode (``ValueError`` for a skipped or
    foreign record)."""
    from stages.training.records import record_to_state

    meta = record["meta"]
    if meta.get("kind") != KIND:
        raise ValueError(f"not a recognizer checkpoint (kind {meta.get('kind')!r})")
    if meta.get("skipped"):
        raise ValueError(f"the recognizer stage trained nothing: {meta['skipped']}")
    model = _module()(meta["input_size"], meta["num_classes"], hidden=meta["hidden"], layers=meta["layers"],
                      feature_dim=meta["feature_dim"], hidden_init=meta["hidden_init"])
    model.load_state_dict(record_to_state(record))
    return model.eval()


def recognizer_digest(record: dict) -> str:
    """sha256 of the record's weight bytes (the metrics JSON names the evaluator by it)."""
    return hashlib.sha256(np.asarray(record["weights"], np.uint8).tobytes()).hexdigest()
