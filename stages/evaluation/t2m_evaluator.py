"""Text–motion matching evaluator for text-to-motion metrics: the modules, the text inputs, and our own
contrastively trained evaluator (docs/evaluation.md).

Architecture (humanml3d_t2mgpt.md §5.7; the released ``text_mot_match`` modules' names and shapes, so
the official ``finest.tar`` loads into the same classes, :mod:`stages.evaluation.t2m_official`):

* ``MovementConvEncoder``: (B, T, 259) features without the 4 foot contacts -> two Conv1d(k4, s2, p1)
  + Dropout 0.2 + LeakyReLU 0.2 -> Linear: (B, T/4, latent).
* ``MotionEncoderBiGRUCo``: Linear -> BiGRU (packed by length / 4, learned initial state ``hidden``)
  -> Linear, LayerNorm, LeakyReLU, Linear: (B, coemb).
* ``TextEncoderBiGRUCo``: word vector + Linear(15 POS one-hot -> word) -> Linear -> BiGRU (packed by
  caption length) -> the same head: (B, coemb).

Text inputs are the HumanML3D ``word/POS`` tokens, ``sos/OTHER`` + at most 20 tokens + ``eos/OTHER``,
padded with ``unk/OTHER`` to 22; words in the five VIP lists take that category instead of their POS
(the text-to-motion ``WordVectorizer``). Our evaluator has no GloVe: its word vectors are fixed and
hashed (:func:`hashed_word_vector`: 300 bytes of BLAKE2b per word, centred, unit variance), so every
word, seen in training or not, has a deterministic vector. :func:`train_evaluator` trains it on
caption/motion pairs: symmetric InfoNCE over the batch with logits = -distance / temperature (the
metrics rank by Euclidean distance), optionally plus the released hinge loss (positives d^2, the
batch rolled by one as negatives max(0, margin - d)^2).
"""

from __future__ import annotations

import functools
import hashlib
import re
from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

import numpy as np

# POS one-hot order and VIP word lists of text-to-motion utils/word_vectorizer.py (facts, re-typed).
POS_ENUMERATOR = ("VERB", "NOUN", "DET", "ADP", "NUM", "AUX", "PRON", "ADJ", "ADV", "Loc_VIP", "Body_VIP",
                  "Obj_VIP", "Act_VIP", "Desc_VIP", "OTHER")
VIP_WORDS = {
    "Loc_VIP": ("left", "right", "clockwise", "counterclockwise", "anticlockwise", "forward", "back", "backward",
                "up", "down", "straight", "curve"),
    "Body_VIP": ("arm", "chin", "foot", "feet", "face", "hand", "mouth", "leg", "waist", "eye", "knee", "shoulder",
                 "thigh"),
    "Obj_VIP": ("stair", "dumbbell", "chair", "window", "floor", "car", "ball", "handrail", "baseball", "basketball"),
    "Act_VIP": ("walk", "run", "swing", "pick", "bring", "kick", "put", "squat", "throw", "hop", "dance", "jump",
                "turn", "stumble", "stop", "sit", "lift", "lower", "raise", "wash", "stand", "kneel", "stroll", "rub",
                "bend", "balance", "flap", "jog", "shuffle", "lean", "rotate", "spin", "spread", "climb"),
    "Desc_VIP": ("slowly", "carefully", "fast", "careful", "slow", "quickly", "happy", "angry", "sad", "happily",
                 "angrily", "sadly"),
}
_VIP = {w: cat for cat, words in VIP_WORDS.items() for w in words}
_WORD = re.compile(r"[a-z]+")
CONTACT_DIMS = 4  # the evaluator drops the last 4 feature dims (foot contacts): motions[..., :-4]


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes (released: ``evaluator_wrapper.py`` fixes word 300, POS 15, text 512, motion 1024,
    co-embedding 512; the movement encoder 512/512 are text-to-motion's option defaults)."""

    dim_pose: int = 263
    dim_word: int = 300
    dim_pos_ohot: int = len(POS_ENUMERATOR)
    dim_text_hidden: int = 512
    dim_movement_enc_hidden: int = 512
    dim_movement_latent: int = 512
    dim_motion_hidden: int = 1024
    dim_coemb_hidden: int = 512
    max_text_len: int = 20
    unit_length: int = 4


PRESETS = {"paper": EvaluatorConfig(),
           "tiny": EvaluatorConfig(dim_text_hidden=32, dim_movement_enc_hidden=32, dim_movement_latent=32,
                                   dim_motion_hidden=32, dim_coemb_hidden=32)}


# -- text inputs ----------------------------------------------------------------------------------------

def caption_tokens(text: str, tokens: Sequence[str] | str | None = None) -> list[str]:
    """The caption's ``word/POS`` tokens; without any, its lower-case words tagged ``OTHER``."""
    if isinstance(tokens, str):
        tokens = tokens.split()
    if tokens:
        return [str(t) for t in tokens]
    return [f"{w}/OTHER" for w in _WORD.findall(str(text).lower())]


def pos_one_hot(pos: str) -> np.ndarray:
    out = np.zeros(len(POS_ENUMERATOR), np.float32)
    out[POS_ENUMERATOR.index(pos) if pos in POS_ENUMERATOR else POS_ENUMERATOR.index("OTHER")] = 1.0
    return out


def text_inputs(token_lists: Sequence[Sequence[str]], word_vector: Callable[[str], np.ndarray | None],
                max_text_len: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Word vectors (B, L, W), POS one-hots (B, L, 15) and lengths (B,) with L = max_text_len + 2.

    ``word_vector(word)`` returns the word's vector or None (unknown: the ``unk`` vector, POS OTHER).
    """
    length = max_text_len + 2
    unk = word_vector("unk")
    if unk is None:
        raise ValueError("text inputs: the word vectors have no 'unk' entry")
    words = np.zeros((len(token_lists), length, unk.shape[0]), np.float32)
    pos = np.zeros((len(token_lists), length, len(POS_ENUMERATOR)), np.float32)
    lens = np.zeros(len(token_lists), np.int64)
    for b, tokens in enumerate(token_lists):
        seq = ["sos/OTHER", *list(tokens)[:max_text_len], "eos/OTHER"]
        lens[b] = len(seq)
        seq += ["unk/OTHER"] * (length - len(seq))
        for i, token in enumerate(seq):
            word, _, tag = str(token).rpartition("/") if "/" in str(token) else (str(token), "", "OTHER")
            vec = word_vector(word)
            if vec is None:
                vec, tag = unk, "OTHER"
            else:
                tag = _VIP.get(word, tag)
            words[b, i] = vec
            pos[b, i] = pos_one_hot(tag)
    return words, pos, lens


@functools.lru_cache(maxsize=1 << 16)
def hashed_word_vector(word: str, dim: int = 300) -> np.ndarray:
    """Our fixed word vector: ``dim`` BLAKE2b bytes of the word (64-byte blocks keyed by a counter),
    centred and scaled to unit variance (uniform bytes have std 73.9). The same on every platform;
    every word has one. Cached; the array is read-only."""
    out = bytearray()
    block = 0
    while len(out) < dim:
        out += hashlib.blake2b(str(word).encode("utf-8") + b"\x00" + block.to_bytes(4, "little"), digest_size=64,
                               person=b"mp-t2m-words").digest()
        block += 1
    vec = (np.frombuffer(bytes(out[:dim]), np.uint8).astype(np.float32) - np.float32(127.5)) / np.float32(73.9)
    vec.setflags(write=False)
    return vec


# -- modules --------------------------------------------------------------------------------------------

def build_modules(cfg: EvaluatorConfig):
    """(movement_encoder, text_encoder, motion_encoder) for ``cfg``, initialised from torch's RNG."""
    import torch
    from torch import nn
    from torch.nn.utils.rnn import pack_padded_sequence

    def init(module: nn.Module) -> None:
        for m in module.modules():
            if isinstance(m, (nn.Conv1d, nn.Linear)):
                nn.init.xavier_normal_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    class MovementConvEncoder(nn.Module):
        def __init__(self, input_size: int, hidden_size: int, output_size: int):
            super().__init__()
            self.main = nn.Sequential(nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2),
                                      nn.LeakyReLU(0.2), nn.Conv1d(hidden_size, output_size, 4, 2, 1),
                                      nn.Dropout(0.2), nn.LeakyReLU(0.2))
            self.out_net = nn.Linear(output_size, output_size)
            init(self)

        def forward(self, x):  # (B, T, D) -> (B, T // 4, out)
            return self.out_net(self.main(x.permute(0, 2, 1)).permute(0, 2, 1))

    class _BiGRUCo(nn.Module):
        def __init__(self, input_size: int, hidden_size: int, output_size: int):
            super().__init__()
            self.input_emb = nn.Linear(input_size, hidden_size)
            self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
            self.output_net = nn.Sequential(nn.Linear(2 * hidden_size, hidden_size), nn.LayerNorm(hidden_size),
                                            nn.LeakyReLU(0.2), nn.Linear(hidden_size, output_size))
            init(self.input_emb)
            init(self.output_net)
            self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))

        def _encode(self, x, lengths):
            packed = pack_padded_sequence(self.input_emb(x), lengths.cpu().long(), batch_first=True,
                                          enforce_sorted=False)
            _, last = self.gru(packed, self.hidden.repeat(1, x.shape[0], 1).contiguous())
            return self.output_net(torch.cat([last[0], last[1]], dim=-1))

    class MotionEncoderBiGRUCo(_BiGRUCo):
        def forward(self, movements, lengths):  # lengths in movement steps (frames // 4)
            return self._encode(movements, lengths)

    class TextEncoderBiGRUCo(_BiGRUCo):
        def __init__(self, word_size: int, pos_size: int, hidden_size: int, output_size: int):
            super().__init__(word_size, hidden_size, output_size)
            self.pos_emb = nn.Linear(pos_size, word_size)
            init(self.pos_emb)

        def forward(self, word_embs, pos_onehot, lengths):
            return self._encode(word_embs + self.pos_emb(pos_onehot), lengths)

    movement = MovementConvEncoder(cfg.dim_pose - CONTACT_DIMS, cfg.dim_movement_enc_hidden, cfg.dim_movement_latent)
    text = TextEncoderBiGRUCo(cfg.dim_word, cfg.dim_pos_ohot, cfg.dim_text_hidden, cfg.dim_coemb_hidden)
    motion = MotionEncoderBiGRUCo(cfg.dim_movement_latent, cfg.dim_motion_hidden, cfg.dim_coemb_hidden)
    return movement, text, motion


PARTS = ("movement_encoder", "text_encoder", "motion_encoder")


def expected_shapes(cfg: EvaluatorConfig) -> dict[str, dict[str, tuple[int, ...]]]:
    """Every state-dict key and shape of the three modules (built on the meta device)."""
    import torch

    with torch.device("meta"):
        modules = build_modules(cfg)
    return {part: {k: tuple(v.shape) for k, v in m.state_dict().items()} for part, m in zip(PARTS, modules)}


# -- the evaluator ---------------------------------------------------------------------------------------

class T2MEvaluator:
    """Text and motion embeddings from the three modules (eval mode, no gradients, float64 out).

    Motions are raw 263-d features (T, 263); they are normalised with ``mean``/``std`` (the
    statistics the evaluator was trained with), their contacts dropped, zero-padded and packed by
    length // unit_length. The padding matters: the movement encoder's last used window reads up to
    3 frames past a clip's end, which the reference pads with zeros (to 196 frames); we pad the batch
    to its longest clip + 3 frames (rounded up to a unit), which gives the same values.
    """

    def __init__(self, modules, cfg: EvaluatorConfig, word_vector: Callable[[str], np.ndarray | None],
                 mean: np.ndarray, std: np.ndarray, *, kind: str, digest: str, info: dict | None = None,
                 device: str = "cpu", chunk: int = 256):
        self.movement, self.text, self.motion = (m.to(device).eval() for m in modules)
        self.cfg, self.word_vector, self.kind, self.digest, self.device = cfg, word_vector, kind, digest, device
        self.mean = np.asarray(mean, np.float64).reshape(-1)
        self.std = np.asarray(std, np.float64).reshape(-1)
        self.info, self.chunk = dict(info or {}), int(chunk)

    @property
    def dim(self) -> int:
        return self.cfg.dim_coemb_hidden

    def describe(self) -> dict:
        return {"kind": self.kind, "digest": self.digest, "config": asdict(self.cfg), **self.info}

    def text_tensors(self, token_lists: Sequence[Sequence[str]]):
        import torch

        w, p, n = text_inputs(token_lists, self.word_vector, self.cfg.max_text_len)
        return (torch.from_numpy(w).to(self.device), torch.from_numpy(p).to(self.device), torch.from_numpy(n))

    def motion_tensors(self, motions: Sequence[np.ndarray]):
        """Normalised, contact-free, zero-padded (B, T, 259) batch and movement lengths (B,)."""
        import torch

        unit = self.cfg.unit_length
        lens = [int(np.asarray(m).shape[0]) for m in motions]
        if min(lens) < unit:
            raise ValueError(f"evaluator: motions need at least {unit} frames (got {min(lens)})")
        t_max = -(-(max(lens) + 3) // unit) * unit
        x = np.zeros((len(motions), t_max, self.cfg.dim_pose - CONTACT_DIMS), np.float32)
        for b, m in enumerate(motions):
            m = np.asarray(m, np.float64)
            if m.ndim != 2 or m.shape[1] != self.cfg.dim_pose:
                raise ValueError(f"evaluator: expected ({self.cfg.dim_pose})-d features, got {m.shape}")
            x[b, :lens[b]] = ((m - self.mean) / self.std)[:, :-CONTACT_DIMS]
        return torch.from_numpy(x).to(self.device), torch.as_tensor([n // unit for n in lens])

    def embed_texts(self, token_lists: Sequence[Sequence[str]]) -> np.ndarray:
        import torch

        out = []
        with torch.no_grad():
            for i in range(0, len(token_lists), self.chunk):
                out.append(self.text(*self.text_tensors(token_lists[i:i + self.chunk])).double().cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, self.dim))

    def embed_motions(self, motions: Sequence[np.ndarray]) -> np.ndarray:
        import torch

        out = []
        with torch.no_grad():
            for i in range(0, len(motions), self.chunk):
                x, lens = self.motion_tensors(motions[i:i + self.chunk])
                out.append(self.motion(self.movement(x), lens).double().cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, self.dim))


def load_modules(cfg: EvaluatorConfig, states: dict[str, dict], where: str):
    """The three modules with ``states[part]`` loaded; a missing/unexpected key or a wrong shape is a
    ``ValueError`` naming ``where`` (a file or stage) and the key."""
    expected = expected_shapes(cfg)
    for part in PARTS:
        if part not in states or not isinstance(states[part], dict):
            raise ValueError(f"{where}: no state dict {part!r} (holds {sorted(states)})")
        got, want = states[part], expected[part]
        missing, extra = sorted(set(want) - set(got)), sorted(set(got) - set(want))
        if missing or extra:
            raise ValueError(f"{where}: {part}: missing keys {missing}, unexpected keys {extra}")
        for key, shape in want.items():
            if tuple(got[key].shape) != shape:
                raise ValueError(f"{where}: {part}.{key} has shape {tuple(got[key].shape)}, expected {shape}")
    modules = build_modules(cfg)
    for part, module in zip(PARTS, modules):
        module.load_state_dict(states[part])
    return modules


# -- our evaluator as a checkpoint record ----------------------------------------------------------------

def state_of(modules, mean: np.ndarray, std: np.ndarray) -> dict[str, Any]:
    """One flat state dict: ``<part>.<key>`` for the modules, ``stats.mean`` / ``stats.std``."""
    import torch

    state = {f"{part}.{k}": v.detach().cpu().clone() for part, m in zip(PARTS, modules)
             for k, v in m.state_dict().items()}
    state["stats.mean"] = torch.as_tensor(np.asarray(mean, np.float32))
    state["stats.std"] = torch.as_tensor(np.asarray(std, np.float32))
    return state


def evaluator_from_state(state: dict[str, Any], meta: dict, *, digest: str, where: str,
                         device: str = "cpu") -> T2MEvaluator:
    """Our evaluator back from :func:`state_of` + its metadata (``config``, ``word_vectors``)."""
    if meta.get("kind") != "t2m-evaluator":
        raise ValueError(f"{where}: a {meta.get('kind')!r} record, not a t2m-evaluator")
    cfg = EvaluatorConfig(**meta["config"])
    parts: dict[str, dict] = {}
    for key, value in state.items():
        part, _, sub = key.partition(".")
        if part in PARTS:
            parts.setdefault(part, {})[sub] = value
    modules = load_modules(cfg, parts, where)
    dim = int(meta.get("word_vectors", {}).get("dim", cfg.dim_word))
    return T2MEvaluator(modules, cfg, functools.partial(hashed_word_vector, dim=dim),
                        state["stats.mean"].numpy(), state["stats.std"].numpy(), kind="ours", digest=digest,
                        info={"preset": meta.get("preset"), "step": meta.get("step"),
                              "word_vectors": meta.get("word_vectors"), "loss": meta.get("loss")}, device=device)


def record_digest(record: dict) -> str:
    return "sha256:" + hashlib.sha256(np.asarray(record["weights"]).tobytes()).hexdigest()


def evaluator_from_record(record: dict, where: str = "stage t2m_evaluator", device: str = "cpu") -> T2MEvaluator:
    from stages.training.records import record_to_state

    return evaluator_from_state(record_to_state(record), record["meta"], digest=record_digest(record),
                                where=where, device=device)


# -- training ---------------------------------------------------------------------------------------------

TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    # ours (no published recipe for this loss): batch 32 as the R-precision batches
    "paper": {"batch_size": 32, "lr": 1e-4, "max_steps": 30_000, "temperature": 1.0, "hinge_weight": 0.0,
              "margin": 10.0},
    "tiny": {"batch_size": 32, "lr": 2e-3, "max_steps": 50, "temperature": 1.0, "hinge_weight": 0.0,
             "margin": 10.0},
}


def _seed64(*parts: Any) -> int:
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8, person=b"mp-t2m-eval").digest()
    return int.from_bytes(digest, "little") >> 1


def train_evaluator(items: Sequence[Any], mean: np.ndarray, std: np.ndarray, *, preset: str = "tiny",
                    max_steps: int | None = None, batch_size: int | None = None, lr: float | None = None,
                    temperature: float | None = None, hinge_weight: float | None = None,
                    margin: float | None = None, seed: int = 0, max_motion_length: int = 196,
                    device: str = "cpu", config: EvaluatorConfig | None = None) -> tuple[dict[str, Any], dict]:
    """Train our evaluator on ``items`` (:class:`stages.evaluation.t2m_protocol.EvalItem`: raw motion
    + captions). Step ``s`` draws its batch, captions and crops from (seed, s) and reseeds torch's
    dropout from them, so a run is a pure function of its arguments. Returns (state, meta) for
    :func:`evaluator_from_state` / ``state_to_record``. ``config`` replaces the preset's sizes."""
    import torch


    if preset not in PRESETS:
        raise ValueError(f"t2m evaluator: preset must be one of {sorted(PRESETS)}, not {preset!r}")
    recipe = dict(TRAIN_PRESETS[preset])
    for key, value in (("max_steps", max_steps), ("batch_size", batch_size), ("lr", lr),
                       ("temperature", temperature), ("hinge_weight", hinge_weight), ("margin", margin)):
        if value is not None:
            recipe[key] = value
    if len(items) < 2:
        raise ValueError(f"t2m evaluator: need at least 2 caption/motion items to train, got {len(items)}")
    cfg = config or PRESETS[preset]
    torch.manual_seed(_seed64(seed, "init"))
    modules = build_modules(cfg)
    ev = T2MEvaluator(modules, cfg, functools.partial(hashed_word_vector, dim=cfg.dim_word), mean, std,
                      kind="ours", digest="", device=device)
    for m in modules:
        m.train()
    params = [p for m in modules for p in m.parameters()]
    opt = torch.optim.AdamW(params, lr=float(recipe["lr"]), weight_decay=0.0)
    n, batch = len(items), min(int(recipe["batch_size"]), len(items))
    tau, w_hinge, margin_v = float(recipe["temperature"]), float(recipe["hinge_weight"]), float(recipe["margin"])
    losses: list[float] = []
    for step in range(int(recipe["max_steps"])):
        rng = np.random.default_rng([seed, step, 0xE7A1])
        picks = rng.choice(n, batch, replace=False)
        tokens, motions = [], []
        for i in picks:
            item = items[int(i)]
            cap = item.captions[int(rng.integers(len(item.captions)))]
            start, length = crop_window(item.motion.shape[0], rng, cfg.unit_length, max_motion_length)
            tokens.append(cap[1])
            motions.append(item.motion[start:start + length])
        torch.manual_seed(_seed64(seed, step, "dropout"))
        t = ev.text(*ev.text_tensors(tokens))
        x, lens = ev.motion_tensors(motions)
        m = ev.motion(ev.movement(x), lens)
        d = torch.sqrt(((t[:, None, :] - m[None, :, :]) ** 2).sum(-1) + 1e-8)
        target = torch.arange(batch, device=d.device)
        loss = 0.5 * (torch.nn.functional.cross_entropy(-d / tau, target)
                      + torch.nn.functional.cross_entropy(-d.T / tau, target))
        if w_hinge:
            neg = torch.diagonal(torch.roll(d, 1, dims=1))
            loss = loss + w_hinge * ((torch.diagonal(d) ** 2).mean() + (torch.clamp(margin_v - neg, min=0) ** 2).mean())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    k = max(1, len(losses) // 10)
    meta = {"kind": "t2m-evaluator", "preset": preset, "config": asdict(cfg), "step": len(losses),
            "train": recipe, "seed": int(seed), "items": n,
            "word_vectors": {"kind": "hashed-blake2b", "dim": cfg.dim_word, "version": 1},
            "loss": {"first": float(np.mean(losses[:k])) if losses else None,
                     "last": float(np.mean(losses[-k:])) if losses else None}}
    return state_of(modules, mean, std), meta


__all__ = ["train_evaluator", "TRAIN_PRESETS", "POS_ENUMERATOR", "VIP_WORDS", "EvaluatorConfig", "PRESETS",
           "T2MEvaluator", "build_modules", "caption_tokens", "text_inputs", "hashed_word_vector", "load_modules",
           "expected_shapes", "state_of", "evaluator_from_state", "evaluator_from_record", "record_digest"]


def crop_window(frames: int, rng: np.random.Generator, unit: int = 4, max_length: int = 196) -> tuple[int, int]:
    """(start, length): ``(T // unit) * unit`` frames with probability 2/3, one unit fewer with 1/3
    (never below one unit), at most ``max_length``; the offset uniform over the valid starts."""
    units = frames // unit
    if units < 1:
        raise ValueError(f"crop: a motion of {frames} frames is shorter than one unit ({unit})")
    if int(rng.integers(3)) == 2 and units > 1:
        units -= 1
    length = min(units * unit, (max_length // unit) * unit)
    return int(rng.integers(0, frames - length + 1)), length
