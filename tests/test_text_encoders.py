"""Caption encoders (stages/training/text_encoders.py): hashing determinism, errors, caching."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stages.training.text_encoders import (HashingTextEncoder, TextEncoder, encode_cached,
                                           make_text_encoder)

REPO = Path(__file__).resolve().parent.parent
TEXTS = ["a man kicks something with his left leg.", "A person walks forward, then turns around.", ""]


def test_hashing_is_deterministic_normalised_and_distinguishes_texts():
    enc = make_text_encoder("hashing", dim=64)
    assert isinstance(enc, TextEncoder) and enc.name == "hashing" and enc.dim == 64
    a = enc.encode(TEXTS).numpy()
    assert a.shape == (3, 64) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-6)  # the empty text too
    assert np.array_equal(a, HashingTextEncoder(64).encode(TEXTS).numpy())
    assert not np.allclose(a[0], a[1])
    # case and punctuation do not matter; word order does (bigrams)
    b = enc.encode(["A MAN kicks something, with his left leg", "leg left his with something kicks man a"]).numpy()
    assert np.array_equal(a[0], b[0]) and not np.allclose(a[0], b[1])
    # shared words give a positive similarity, disjoint ones about none
    s = enc.encode(["a man walks", "a man runs", "jump twice"]).numpy()
    assert s[0] @ s[1] > 0.3 and abs(s[0] @ s[2]) < 0.3


def test_hashing_is_stable_across_processes():
    """Another interpreter (another PYTHONHASHSEED) gives the same bytes; a pinned bucket guards
    against a silent change of the hashing."""
    code = ("import sys; sys.path.insert(0, %r); from stages.training.text_encoders import HashingTextEncoder as H;"
            "print(H(512).encode_numpy(%r).tobytes().hex())") % (str(REPO), TEXTS)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONHASHSEED": "12345", "PATH": "/usr/bin:/bin"})
    here = HashingTextEncoder(512).encode_numpy(TEXTS)
    assert bytes.fromhex(out.stdout.strip()) == here.tobytes()
    # pinned values: BLAKE2b-64 (person "motionpipe-txt") of "walk"; 3 unigrams + 2 bigrams into 8 buckets
    assert HashingTextEncoder(1 << 20)._bucket("walk") == (668825, -1.0)
    assert HashingTextEncoder(512)._bucket("walk") == (153, -1.0)
    np.testing.assert_allclose(HashingTextEncoder(8).encode_numpy(["a man walks"])[0],
                               [0.8164966, 0, 0, 0, 0.4082483, 0, 0.4082483, 0], atol=1e-6)


def test_network_encoders_need_local_weights(tmp_path):
    with pytest.raises(ValueError, match="text-encoder-weights"):
        make_text_encoder("clip")
    with pytest.raises(ValueError, match="no such file"):
        make_text_encoder("clip", weights=tmp_path / "ViT-B-32.pt")
    with pytest.raises(ValueError, match="no such folder"):
        make_text_encoder("minilm", weights=tmp_path / "all-MiniLM-L6-v2")
    with pytest.raises(ValueError, match="one of"):
        make_text_encoder("glove")


def test_missing_packages_are_named(tmp_path):
    weights = tmp_path / "ViT-B-32.pt"
    weights.write_bytes(b"not really")
    folder = tmp_path / "minilm"
    folder.mkdir()
    for module, kind, path in (("clip", "clip", weights), ("sentence_transformers", "minilm", folder)):
        try:
            __import__(module)
        except ImportError:
            if kind == "clip":
                try:
                    __import__("open_clip")
                    continue
                except ImportError:
                    pass
            with pytest.raises(ValueError, match="sentence-transformers" if kind == "minilm" else "open_clip"):
                make_text_encoder(kind, weights=path)


class _Counting:
    name, dim, cacheable = "counting", 3, True

    def __init__(self):
        self.seen: list[str] = []

    def encode(self, texts):
        import torch

        self.seen += texts
        return torch.tensor([[len(t), t.count("a"), 1.0] for t in texts], dtype=torch.float32)

    def describe(self):
        return {"name": self.name, "dim": self.dim}


def test_encode_cached_reuses_the_cache_file(tmp_path):
    cache = tmp_path / "cache.pt"
    enc = _Counting()
    first = encode_cached(enc, ["abc", "a", "abc"], cache)
    assert first.shape == (3, 3) and sorted(enc.seen) == ["a", "abc"] and cache.exists()
    again = _Counting()
    second = encode_cached(again, ["a", "banana"], cache)
    assert again.seen == ["banana"]  # "a" came from the file
    assert second[0].tolist() == first[1].tolist() and second[1].tolist() == [6.0, 3.0, 1.0]


def _fake_clip(monkeypatch) -> list[str]:
    """A stand-in ``clip`` package whose model's features depend on the weights file's first byte."""
    import types

    import torch

    encoded: list[str] = []

    class Model(torch.nn.Module):
        def __init__(self, offset: float):
            super().__init__()
            self.text_projection = torch.nn.Parameter(torch.zeros(4, 4))
            self.offset = offset

        def encode_text(self, tokens):
            return tokens.float() + self.offset

    def tokenize(texts, truncate):
        encoded.extend(texts)
        return torch.tensor([[len(t), t.count("a"), 1, 0] for t in texts])

    module = types.ModuleType("clip")
    module.load = lambda path, device, jit: (Model(float(Path(path).read_bytes()[0])), None)
    module.tokenize = tokenize
    monkeypatch.setitem(sys.modules, "clip", module)
    return encoded


def test_the_clip_cache_is_keyed_by_the_weights_content_not_its_name(tmp_path, monkeypatch):
    import hashlib
    import os
    import time

    encoded = _fake_clip(monkeypatch)
    weights, cache = tmp_path / "ViT-B-32.pt", tmp_path / "text_cache-clip-4.pt"
    weights.write_bytes(b"\x01" * 64)
    first = make_text_encoder("clip", weights=weights)
    a = encode_cached(first, TEXTS, cache)
    assert sorted(encoded) == sorted(TEXTS) and a[0].tolist() == [40.0 + 1, 2 + 1, 1 + 1, 0 + 1]
    encoded.clear()
    assert encode_cached(make_text_encoder("clip", weights=weights), TEXTS, cache).tolist() == a.tolist()
    assert encoded == []  # same weights: served from the cache file
    # other weights under the same name, same size and mtime: describe() cannot tell them apart
    mtime = weights.stat().st_mtime_ns
    time.sleep(0.05)  # past the file system's coarse clock tick, so the ctime moves
    weights.write_bytes(b"\x02" * 64)
    os.utime(weights, ns=(mtime, mtime))
    second = make_text_encoder("clip", weights=weights)
    assert second.describe() == first.describe()
    b = encode_cached(second, TEXTS, cache)
    assert sorted(encoded) == sorted(TEXTS)  # recomputed, not the stale features
    assert (b - a).tolist() == [[1.0] * 4] * 3
    encoded.clear()
    assert encode_cached(make_text_encoder("clip", weights=weights), TEXTS, cache).tolist() == b.tolist()
    assert encoded == [] and not list(tmp_path.glob("*.tmp"))
    # the key is describe() plus the sha256 of the bytes
    import torch

    key = torch.load(cache, weights_only=True)["encoder"]
    assert key == {**second.describe(), "weights_sha256": hashlib.sha256(b"\x02" * 64).hexdigest()}


def test_a_model_folder_digest_follows_its_files(tmp_path):
    from stages.training.text_encoders import weights_digest

    folder = tmp_path / "all-MiniLM-L6-v2"
    (folder / "1_Pooling").mkdir(parents=True)
    (folder / "model.safetensors").write_bytes(b"weights")
    (folder / "1_Pooling" / "config.json").write_text("{}")
    before = weights_digest(folder)
    (folder / ".cache").mkdir()
    (folder / ".cache" / "lock").write_text("x")
    assert weights_digest(folder) == before  # hidden bookkeeping is not the model
    (folder / "1_Pooling" / "config.json").write_text("[]")
    assert weights_digest(folder) != before
    (folder / "1_Pooling" / "config.json").write_text("{}")
    assert weights_digest(folder) == before
    (folder / "1_Pooling" / "config.json").rename(folder / "config.json")  # same bytes, other place
    assert weights_digest(folder) != before


def test_an_unreadable_cache_file_is_recomputed_and_replaced(tmp_path):
    cache = tmp_path / "cache.pt"
    cache.write_bytes(b"PK\x03\x04 truncated")
    enc = _Counting()
    out = encode_cached(enc, ["abc", "a"], cache)
    assert sorted(enc.seen) == ["a", "abc"] and out[0].tolist() == [3.0, 1.0, 1.0]
    again = _Counting()
    encode_cached(again, ["a"], cache)
    assert again.seen == [] and not list(tmp_path.glob("*.tmp"))
