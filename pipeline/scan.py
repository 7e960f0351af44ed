"""Scanning source trees: clip id -> file, with content digests memoised by file identity.

A file's digest is reused while its ``(size, mtime_ns, inode)`` is unchanged, so rescanning a
large raw tree costs one ``stat`` per file. Changed and new files are hashed on a small thread
pool (hashlib releases the GIL).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .dag import Source
from .digest import file_sha256
from .errors import SourceError
from .source_files import ScanResult, SourceFile, pattern_matcher


def _walk(root: str, pattern: str) -> list[tuple[str, os.stat_result]]:
    match = pattern_matcher(pattern)
    found: list[tuple[str, os.stat_result]] = []
    stack = [""]
    while stack:
        rel_dir = stack.pop()
        with os.scandir(os.path.join(root, rel_dir) if rel_dir else root) as it:
            for entry in it:
                rel = f"{rel_dir}/{entry.name}" if rel_dir else entry.name
                if entry.is_dir():
                    stack.append(rel)
                elif entry.is_file() and match(rel):
                    found.append((rel, entry.stat()))
    found.sort(key=lambda item: item[0])
    return found


def file_identity(st: os.stat_result) -> str:
    """What the memo compares: a file whose size, mtime and inode are unchanged is not re-hashed."""
    return f"{st.st_size}:{st.st_mtime_ns}:{st.st_ino}"


def scan_source(source: Source, root: Path | str, memo: dict[str, tuple[str, str]],
                hash_threads: int = 4) -> ScanResult:
    """List ``root`` (a folder, or an fsspec URL: see ``remote_sources``) for ``source`` and digest
    every file (memo hits are free).

    ``memo`` maps a relative path to ``(file_identity, digest)`` from the last scan."""
    if isinstance(root, str):
        if "://" in root or "::" in root:
            from .remote_sources import scan_remote_source

            return scan_remote_source(source, root, memo)
        root = Path(root)
    if not root.is_dir():
        raise SourceError(f"source {source.name!r}: {root} is not a folder")
    listing = _walk(str(root), source.pattern)
    digests: dict[str, str] = {}
    to_hash: list[tuple[str, os.stat_result]] = []
    for rel, st in listing:
        hit = memo.get(rel)
        if hit is not None and hit[0] == file_identity(st):
            digests[rel] = hit[1]
        else:
            to_hash.append((rel, st))
    updates: list[tuple[str, int, int, int, str]] = []
    if to_hash:
        with ThreadPoolExecutor(max_workers=hash_threads) as pool:
            hashed = pool.map(lambda item: file_sha256(os.path.join(root, item[0])), to_hash)
            for (rel, st), digest in zip(to_hash, hashed):
                digests[rel] = digest
                updates.append((rel, st.st_size, st.st_mtime_ns, st.st_ino, digest))
    files: dict[str, SourceFile] = {}
    base = str(root)
    clip_id = source.clip_id
    for rel, st in listing:
        clip = clip_id(rel)
        if clip in files:
            raise SourceError(f"source {source.name!r}: files {files[clip].rel} and {rel} "
                              f"both map to clip id {clip!r}")
        files[clip] = SourceFile(f"{base}/{rel}", rel, digests[rel], st.st_size)
    present = {rel for rel, _ in listing}
    removed = sorted(set(memo) - present)
    return ScanResult(files=dict(sorted(files.items())), memo_updates=updates, memo_removed=removed,
                      hashed=len(to_hash))
