"""Canonical JSON and sha256 digests: the only way the engine turns values into keys.

Canonical JSON: sorted keys, no whitespace, UTF-8, tuples as lists, floats written with
``repr`` (shortest round-trip form), NaN/inf refused. Two equal values always give the same
bytes, on every machine.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any, Iterable


def _check_floats(value: Any, path: str = "$") -> None:
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{path}: non-finite float {value!r} cannot be part of a key")
    elif isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{path}: key {k!r} is not a string")
            _check_floats(v, f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_floats(v, f"{path}[{i}]")


def canonical_json(value: Any) -> str:
    """Return the canonical JSON text of a JSON-compatible value."""
    _check_floats(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of bytes."""
    return hashlib.sha256(data).hexdigest()


def sha256_text(text: str) -> str:
    """Hex sha256 of a string's UTF-8 bytes."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def digest_json(value: Any) -> str:
    """Hex sha256 of a value's canonical JSON."""
    return sha256_text(canonical_json(value))


def merkle_root(pairs: Iterable[tuple[str, str]]) -> str:
    """Digest of a sorted ``(clip_id, digest)`` membership list.

    Order-independent on input (it sorts), so a global stage's key changes only when the
    membership or one member's bytes change.
    """
    h = hashlib.sha256()
    for clip_id, digest in sorted(pairs):
        h.update(clip_id.encode("utf-8"))
        h.update(b"\x00")
        h.update(digest.encode("ascii"))
        h.update(b"\n")
    return h.hexdigest()


def file_sha256(path: str, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, streamed."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            block = f.read(chunk)
            if not block:
                break
            h.update(block)
    return h.hexdigest()
