"""Paths read from data files (BABEL ``feat_p``, HumanML3D ``index.csv``) and scanned files.

A data file is not trusted to name files: a path that is absolute, has a drive, climbs with
``..`` or is not POSIX is refused with :class:`PathEscapeError`. The pipeline never opens such a
path: it maps a clean one to a clip id of a scanned source. A scanned file that a symlink leads
out of its root is refused by :func:`inside_root`.
"""

from __future__ import annotations

import os
import posixpath
from pathlib import Path

from stages.readers.errors import ReaderError


class PathEscapeError(ReaderError):
    """A path taken from a data file points outside the configured source root."""


def normalise_relative(path: str, where: str) -> str:
    """``path`` as a clean POSIX relative path (``./`` and doubled slashes removed).

    Refuses absolute paths, Windows drives and backslash paths, ``..`` components, NUL bytes and
    the empty path; ``where`` names the data file and entry in the message.
    """
    if not isinstance(path, str):
        raise PathEscapeError(f"{where}: path must be a string, got {type(path).__name__}")
    if not path or "\x00" in path:
        raise PathEscapeError(f"{where}: path {path!r} is empty or contains a NUL byte")
    if path.startswith(("/", "\\")) or (len(path) > 1 and path[1] == ":") or "\\" in path:
        raise PathEscapeError(f"{where}: path {path!r} is absolute or not a POSIX path; refused")
    parts = [p for p in path.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise PathEscapeError(f"{where}: path {path!r} climbs out of the source root with '..'; refused")
    if not parts:
        raise PathEscapeError(f"{where}: path {path!r} names the source root itself")
    return posixpath.join(*parts)


def inside_root(file_path: str, rel: str) -> bool:
    """Whether a scanned source file (absolute ``file_path``, root-relative ``rel``) really lies
    inside its root once symlinks are resolved."""
    if not file_path.replace(os.sep, "/").endswith(rel):
        return False
    root = Path(file_path[: len(file_path) - len(rel)] or "/").resolve()
    real = Path(file_path).resolve()
    return root in real.parents


def file_sha256(path: str, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, streamed (a record's provenance digest)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
