"""Caption encoders for the T2M-GPT condition, behind one interface (:class:`TextEncoder`).

* ``hashing`` (always available): a signed bag of words. Lower-cased word unigrams (weight 1) and
  bigrams (weight 0.5) are hashed with BLAKE2b (8 bytes, fixed ``person``) into ``dim`` buckets with a
  sign bit, summed and L2-normalised. Seedless and identical in every process and on every platform
  (no Python ``hash()``). It carries no semantics beyond shared words: good for tests and pipelines,
  not for a publishable model.
* ``clip``: the text tower of CLIP (the reference uses ViT-B/32, 512-d) from a local weights file,
  through the ``clip`` package (OpenAI) or else ``open_clip``. Never downloads.
* ``minilm``: a sentence-transformers model from a local folder (e.g. all-MiniLM-L6-v2, 384-d;
  optional extra ``sentence-transformers``). Never downloads.

:func:`encode_cached` encodes a caption list once and, for the network encoders, keeps the features
in a cache file next to the run (reused on resume). The cache is keyed by ``cache_key()`` where an
encoder has one: ``describe()`` plus the sha256 of the weights' bytes (:func:`weights_digest`), so a
different weights file under the same name never reuses stale features.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import re
import secrets
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    import torch

KINDS = ("hashing", "clip", "minilm")
_WORD = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")


@runtime_checkable
class TextEncoder(Protocol):
    name: str
    dim: int

    def encode(self, texts: list[str]) -> "torch.Tensor":  # (B, dim) float32 on the CPU
        ...

    def describe(self) -> dict:  # what checkpoints record: {"name", "dim", ...}
        ...


class HashingTextEncoder:
    """Deterministic signed bag of hashed words (see the module docstring)."""

    name = "hashing"
    cacheable = False  # cheaper to recompute than to load

    def __init__(self, dim: int = 512):
        if int(dim) < 2:
            raise ValueError(f"hashing text encoder: dim must be >= 2, not {dim!r}")
        self.dim = int(dim)

    def features(self, text: str) -> list[tuple[str, float]]:
        """(feature, weight) pairs of one caption: unigrams, then bigrams."""
        words = _WORD.findall(text.lower()) or ["<empty>"]
        return [(w, 1.0) for w in words] + [(f"{a} {b}", 0.5) for a, b in zip(words, words[1:])]

    def _bucket(self, feature: str) -> tuple[int, float]:
        digest = hashlib.blake2b(feature.encode("utf-8"), digest_size=8, person=b"motionpipe-txt").digest()
        v = int.from_bytes(digest, "little")
        return v % self.dim, (-1.0 if v >> 63 else 1.0)

    def encode_numpy(self, texts: list[str]) -> np.ndarray:
        out = np.zeros((len(texts), self.dim), np.float64)
        for i, text in enumerate(texts):
            for feature, weight in self.features(text):
                j, sign = self._bucket(feature)
                out[i, j] += sign * weight
        norms = np.linalg.norm(out, axis=1, keepdims=True)
        return (out / np.where(norms > 0, norms, 1.0)).astype(np.float32)

    def encode(self, texts: list[str]) -> "torch.Tensor":
        import torch

        return torch.from_numpy(self.encode_numpy(list(texts)))

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim, "version": 1}


class ClipTextEncoder:
    """CLIP's text tower from a local weights file (``clip`` package, else ``open_clip``)."""

    name = "clip"
    cacheable = True

    def __init__(self, weights: str | os.PathLike | None, *, model_name: str = "ViT-B/32", device: str = "cpu"):
        path = _local_path(weights, "clip", "a CLIP weights file (e.g. ViT-B-32.pt)", folder=False)
        self.weights = path
        self.device = device
        try:
            import clip  # the OpenAI package: clip.load(<file>) reads the file, no download
        except ImportError:
            clip = None
        if clip is not None:
            model, _ = clip.load(str(path), device=device, jit=False)
            self._tokenize = lambda texts: clip.tokenize(texts, truncate=True)
        else:
            try:
                import open_clip
            except ImportError:
                raise ValueError("text encoder 'clip' needs the 'clip' package (github.com/openai/CLIP) or "
                                 "'open_clip_torch'; neither is importable") from None
            arch = model_name.replace("/", "-")
            model = open_clip.create_model(arch, pretrained=str(path), device=device)
            tokenizer = open_clip.get_tokenizer(arch)
            self._tokenize = tokenizer
        model.eval()
        for p in model.parameters():
            p.requires_grad_(False)
        self.model = model
        self.dim = int(model.text_projection.shape[1])

    def encode(self, texts: list[str]) -> "torch.Tensor":
        import torch

        with torch.no_grad():
            tokens = self._tokenize(list(texts)).to(self.device)
            return self.model.encode_text(tokens).float().cpu()

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim, "weights": self.weights.name}

    def cache_key(self) -> dict:
        """What :func:`encode_cached` keys features by: ``describe()`` and the weights' content digest."""
        return {**self.describe(), "weights_sha256": weights_digest(self.weights)}


class MiniLMTextEncoder:
    """A sentence-transformers model (e.g. all-MiniLM-L6-v2) from a local folder."""

    name = "minilm"
    cacheable = True

    def __init__(self, weights: str | os.PathLike | None, *, device: str = "cpu"):
        folder = _local_path(weights, "minilm", "a sentence-transformers model folder (e.g. all-MiniLM-L6-v2/)",
                             folder=True)
        try:
            from sentence_transformers import SentenceTransformer
        except ImportError:
            raise ValueError("text encoder 'minilm' needs the optional package 'sentence-transformers' "
                             "(pip install sentence-transformers)") from None
        try:
            self.model = SentenceTransformer(str(folder), device=device, local_files_only=True)
        except TypeError:  # older sentence-transformers: no local_files_only (a folder path never downloads)
            self.model = SentenceTransformer(str(folder), device=device)
        self.weights = folder
        self.dim = int(self.model.get_sentence_embedding_dimension())

    def encode(self, texts: list[str]) -> "torch.Tensor":
        import torch

        with torch.no_grad():
            out = self.model.encode(list(texts), convert_to_tensor=True, batch_size=64, show_progress_bar=False)
        return out.float().cpu()

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim, "weights": self.weights.name}

    def cache_key(self) -> dict:
        """What :func:`encode_cached` keys features by: ``describe()`` and the model folder's digest."""
        return {**self.describe(), "weights_sha256": weights_digest(self.weights)}


# (path, dev, inode, size, mtime_ns, ctime_ns) of every file -> digest: each weights file is hashed
# once per process while it is unchanged (ctime moves on any write, even one that restores mtime)
_DIGESTS: dict[tuple, str] = {}


def _file_sha256(path: Path) -> str:
    st = path.stat()
    key = (str(path.resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    hit = _DIGESTS.get(key)
    if hit is None:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
        hit = _DIGESTS[key] = h.hexdigest()
    return hit


def weights_digest(path: str | os.PathLike) -> str:
    """sha256 of a weights file's bytes; for a model folder, sha256 over its files' relative paths and
    sha256s (sorted; hidden entries such as ``.cache/`` skipped). Memoised per process by
    path, inode, size, mtime and ctime."""
    path = Path(path)
    if not path.is_dir():
        return _file_sha256(path)
    h = hashlib.sha256(b"motionpipe-weights-folder\0")
    files = []
    for dirpath, dirnames, filenames in os.walk(path):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        files += [Path(dirpath, f) for f in filenames if not f.startswith(".")]
    for file in sorted(files, key=lambda f: f.relative_to(path).as_posix()):
        h.update(f"{file.relative_to(path).as_posix()}\0{_file_sha256(file)}\n".encode())
    return h.hexdigest()


def _local_path(weights, kind: str, what: str, *, folder: bool) -> Path:
    if weights is None or str(weights) == "":
        raise ValueError(f"text encoder {kind!r} needs {what}: pass --text-encoder-weights PATH "
                         f"(text_encoder_weights=...); motionpipe never downloads weights")
    path = Path(weights).expanduser()
    if not (path.is_dir() if folder else path.is_file()):
        raise ValueError(f"{path}: text encoder {kind!r} needs {what}; "
                         f"{'no such folder' if folder else 'no such file'}")
    return path


def make_text_encoder(kind: str = "hashing", *, dim: int = 512, weights: str | os.PathLike | None = None,
                      device: str = "cpu", **kw) -> TextEncoder:
    """The encoder ``kind`` (``hashing``: ``dim`` buckets; ``clip``/``minilm``: their own dim)."""
    if kind == "hashing":
        return HashingTextEncoder(dim)
    if kind == "clip":
        return ClipTextEncoder(weights, device=device, **kw)
    if kind == "minilm":
        return MiniLMTextEncoder(weights, device=device)
    raise ValueError(f"text encoder must be one of {KINDS}, not {kind!r}")


def encode_cached(encoder: TextEncoder, texts: list[str], cache: str | os.PathLike | None = None,
                  batch_size: int = 256) -> "torch.Tensor":
    """Features (len(texts), dim) float32 of ``texts``; for cacheable encoders, read/extend ``cache``
    (a ``torch.save`` file of {"encoder", "texts", "features"}, loadable with ``weights_only``).
    ``"encoder"`` is the encoder's ``cache_key()`` (else ``describe()``); a file with another key, or
    one that does not load, is ignored and rewritten. Writes go to a temporary file, then
    ``os.replace``, so a crash never leaves a partial cache."""
    import torch

    use_cache = cache is not None and getattr(encoder, "cacheable", False)
    known: dict[str, torch.Tensor] = {}
    key = None
    if use_cache:
        key = encoder.cache_key() if hasattr(encoder, "cache_key") else encoder.describe()
    if use_cache and Path(cache).is_file():
        try:
            stored = torch.load(cache, map_location="cpu", weights_only=True)
        except (OSError, EOFError, RuntimeError, ValueError, pickle.UnpicklingError):  # unreadable: rewrite
            stored = {}
        if isinstance(stored, dict) and stored.get("encoder") == key:
            known = dict(zip(stored["texts"], stored["features"]))
    missing = sorted(set(texts) - set(known))
    for start in range(0, len(missing), batch_size):
        chunk = missing[start:start + batch_size]
        feats = encoder.encode(chunk)
        if tuple(feats.shape) != (len(chunk), encoder.dim):
            raise ValueError(f"text encoder {encoder.name!r} returned {tuple(feats.shape)}, expected "
                             f"({len(chunk)}, {encoder.dim})")
        known.update(zip(chunk, feats.float()))
    if use_cache and missing:
        order = sorted(known)
        tmp = Path(f"{cache}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            torch.save({"encoder": key, "texts": order, "features": torch.stack([known[t] for t in order])}, tmp)
            os.replace(tmp, cache)
        finally:
            tmp.unlink(missing_ok=True)
    if not texts:
        return torch.zeros((0, encoder.dim), dtype=torch.float32)
    return torch.stack([known[t] for t in texts]).float()
