"""What a stage receives for a raw-source file (:class:`SourceFile`), a scan's result, and source
patterns (``*`` crosses folders, ``{a,b}`` alternatives). Scanning itself is ``pipeline.scan``
(local trees) and ``pipeline.remote_sources`` (fsspec URLs).
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from typing import NamedTuple

from .errors import SourceError


class SourceFile(NamedTuple):
    """What a stage receives for a raw-source input: the file, never its parsed content."""

    path: str  # absolute path
    rel: str  # path relative to the source root (POSIX)
    digest: str
    size: int = -1  # bytes, from the scan's listing (local stat or the remote listing); -1: not known

    @property
    def root(self) -> str:
        """The source root the file was found under (``path`` less ``rel``)."""
        return self.path[: len(self.path) - len(self.rel)]

    def read_bytes(self) -> bytes:
        with self.open() as f:
            return f.read()

    def open(self):
        """The file's bytes as a binary file object (an fsspec URL in the coordinator's view of a
        remote source; on a worker ``path`` is always local)."""
        if "://" in self.path:
            import fsspec

            return fsspec.open(self.path, "rb").open()
        return open(self.path, "rb")


@dataclass
class ScanResult:
    files: dict[str, SourceFile]  # clip id -> file, sorted by clip id
    memo_updates: list[tuple[str, int, int, int, str]]  # (rel, size, mtime_ns, inode, digest)
    memo_removed: list[str]
    hashed: int


def expand_braces(pattern: str) -> list[str]:
    """``"{train,val}.json"`` -> ``["train.json", "val.json"]`` (several groups multiply; no nesting)."""
    start = pattern.find("{")
    if start < 0:
        return [pattern]
    end = pattern.find("}", start)
    if end < 0 or "{" in pattern[start + 1:end]:
        raise SourceError(f"source pattern {pattern!r}: unbalanced or nested braces")
    head, tail = pattern[:start], pattern[end + 1:]
    return [head + option + rest for option in pattern[start + 1:end].split(",") for rest in expand_braces(tail)]


def pattern_matcher(pattern: str):
    """The ``match`` function of a source pattern: fnmatch ("*" crosses folders) with ``{a,b}``."""
    return re.compile("|".join(f"(?:{fnmatch.translate(p)})" for p in expand_braces(pattern))).match
