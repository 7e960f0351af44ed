"""Source roots behind fsspec URLs (``[sources.x] path = "s3://bucket/raw"``, ``memory://`` in tests).

Scanning lists the root once (``fs.find(detail=True)``) and digests file contents like a local scan;
the memo identity of a remote file is its size plus a hash of what the backend reports as its
version (ETag, generation, md5, mtime or creation time), kept in the memo's ``inode`` column, so a
rescan costs one listing and re-reads only changed files.

Stages still receive a ``SourceFile`` with a local ``.path``: a worker fetches a remote file into a
content-addressed cache (``$MOTIONPIPE_SOURCE_CACHE``, default ``<tmp>/motionpipe-sources-<uid>``)
under ``<ab>/<digest>/<relative path>``, checks its sha256 against the scanned digest, and reuses it
afterwards. The cache trusts nothing it did not check: every hit is re-hashed, and a copy whose bytes
no longer match its digest is replaced by a fresh fetch (written to a temporary file, verified, then
``os.replace``d, so a crash never leaves a partial file under the final name). The default folder
sits in the shared temp folder, so it is created ``0700`` and refused (``SourceError``) unless it is
a real folder owned by this user and not writable by others; a folder named by
``$MOTIONPIPE_SOURCE_CACHE`` is the user's choice and is only created ``0700`` when missing.

The cache is bounded: ``$MOTIONPIPE_SOURCE_CACHE_BYTES`` (default 20 GiB, :data:`DEFAULT_CACHE_BYTES`).
Every use of a copy refreshes its modification time; after a fetch that adds a file, the least
recently used copies are deleted until the cache is under the bound again, except copies used in
the last :data:`CACHE_GRACE_S` seconds (another worker may be about to read one; a copy deleted
anyway is only fetched again, it is verified on every use).
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
import tempfile
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from .dag import Source
from .errors import SourceError
from .source_files import ScanResult, SourceFile, pattern_matcher

_VERSION_FIELDS = ("ETag", "etag", "e_tag", "generation", "md5Hash", "VersionId", "version_id", "mtime",
                   "LastModified", "last_modified", "updated", "modified", "created")
_CHUNK = 1 << 20
DEFAULT_CACHE_BYTES = 20 << 30  # $MOTIONPIPE_SOURCE_CACHE_BYTES
CACHE_GRACE_S = 600.0  # copies used this recently are never trimmed


def _fs_and_root(url: str) -> tuple[Any, str]:
    from fsspec.core import url_to_fs

    try:
        fs, root = url_to_fs(url)
    except (ImportError, ValueError) as exc:  # "Install s3fs to access S3", "Protocol not known: x"
        raise SourceError(f"source {url!r}: cannot open it: {exc} (its fsspec backend must be installed "
                          f"on the coordinator and every worker)") from None
    return fs, root.rstrip("/")


def remote_identity(info: dict[str, Any]) -> tuple[int, int, int]:
    """``(size, mtime_ns, inode)`` for the memo: the version fields folded into a 60-bit number."""
    size = int(info.get("size") or 0)
    version = "|".join(f"{k}={info[k]}" for k in _VERSION_FIELDS if info.get(k) is not None)
    return size, 0, int(hashlib.sha256(version.encode()).hexdigest()[:15], 16)


def _hash_remote(fs: Any, path: str) -> str:
    h = hashlib.sha256()
    with fs.open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def scan_remote_source(source: Source, url: str, memo: dict[str, tuple[str, str]],
                       hash_threads: int = 8) -> ScanResult:
    """The remote counterpart of ``scan_source``: same result, memo rows and clip ids."""
    fs, root = _fs_and_root(url)
    fs.invalidate_cache(root)
    try:
        found = fs.find(root, detail=True)
    except FileNotFoundError:
        found = {}
    if not found and not fs.isdir(root):
        raise SourceError(f"source {source.name!r}: {url} is not a folder")
    match = pattern_matcher(source.pattern)
    listing: list[tuple[str, str, tuple[int, int, int]]] = []  # (rel, path, identity)
    for path, info in found.items():
        if info.get("type", "file") != "file" or not path.startswith(root + "/"):
            continue
        rel = path[len(root) + 1:]
        if match(rel):
            listing.append((rel, path, remote_identity(info)))
    listing.sort()
    digests: dict[str, str] = {}
    to_hash = []
    for rel, path, ident in listing:
        hit = memo.get(rel)
        if hit is not None and hit[0] == "%d:%d:%d" % ident:
            digests[rel] = hit[1]
        else:
            to_hash.append((rel, path, ident))
    updates = []
    if to_hash:
        with ThreadPoolExecutor(max_workers=hash_threads) as pool:
            for (rel, _, ident), digest in zip(to_hash, pool.map(lambda t: _hash_remote(fs, t[1]), to_hash)):
                digests[rel] = digest
                updates.append((rel, *ident, digest))
    files: dict[str, SourceFile] = {}
    for rel, path, ident in listing:
        clip = source.clip_id(rel)
        if clip in files:
            raise SourceError(f"source {source.name!r}: files {files[clip].rel} and {rel} "
                              f"both map to clip id {clip!r}")
        files[clip] = SourceFile(fs.unstrip_protocol(path), rel, digests[rel], ident[0])  # size from the listing
    removed = sorted(set(memo) - {rel for rel, _, _ in listing})
    return ScanResult(files=dict(sorted(files.items())), memo_updates=updates, memo_removed=removed,
                      hashed=len(to_hash))


def cache_root() -> str:
    """``$MOTIONPIPE_SOURCE_CACHE``, else a per-user folder in the temp folder."""
    explicit = os.environ.get("MOTIONPIPE_SOURCE_CACHE")
    if explicit:
        return explicit
    name = f"motionpipe-sources-{os.getuid()}" if hasattr(os, "getuid") else "motionpipe-sources"
    return os.path.join(tempfile.gettempdir(), name)


def _ready_cache_root() -> str:
    """``cache_root()``, created ``0700`` if missing; the default one must be ours and closed to others
    (another user could pre-create a predictable folder in a shared ``/tmp`` and plant or swap files)."""
    root = cache_root()
    try:
        os.makedirs(root, mode=0o700, exist_ok=True)
    except OSError as exc:
        raise SourceError(f"source cache {root}: cannot create it: {exc}; set MOTIONPIPE_SOURCE_CACHE "
                          f"to a folder of yours") from None
    if not os.environ.get("MOTIONPIPE_SOURCE_CACHE") and hasattr(os, "getuid"):
        st = os.lstat(root)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o022:
            raise SourceError(f"source cache {root} is not a folder owned by this user and closed to others "
                              f"(a symlink, another owner, or group/other-writable); remove it or set "
                              f"MOTIONPIPE_SOURCE_CACHE to a folder of yours")
    return root


def _local_copy_matches(local: str, digest: str) -> bool:
    """Whether ``local`` exists and its bytes hash to ``digest`` (checked on every cache hit)."""
    h = hashlib.sha256()
    try:
        with open(local, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return False
    return h.hexdigest() == digest


def fetch_source_file(url: str, rel: str, digest: str) -> str:
    """A local copy of a remote source file with the scanned ``digest``; raises ``SourceError`` when
    the remote bytes changed since the scan. A cached copy is re-hashed on every call; one that does
    not match (tampered, corrupted) is replaced by a fresh, verified fetch."""
    root = _ready_cache_root()
    local = os.path.join(root, digest[:2], digest, *_cache_parts(rel))
    if _local_copy_matches(local, digest):
        _touch(local)
        return local
    os.makedirs(os.path.dirname(local), exist_ok=True)
    fs, path = _fs_and_root(url)
    tmp = f"{local}.{os.getpid()}.{secrets.token_hex(4)}.part"
    h = hashlib.sha256()
    try:
        with fs.open(path, "rb") as src, open(tmp, "wb") as dst:
            while chunk := src.read(_CHUNK):
                h.update(chunk)
                dst.write(chunk)
        if h.hexdigest() != digest:
            raise SourceError(f"source file {url} changed since the scan (sha256 {h.hexdigest()[:16]}, "
                              f"scanned {digest[:16]}); run again")
        os.replace(tmp, local)  # atomic: over a bad copy too, and readers holding it open keep theirs
    except FileNotFoundError:
        if not _local_copy_matches(local, digest):  # another worker may have fetched it meanwhile
            raise SourceError(f"source file {url} disappeared since the scan; run again") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    trim_cache(root, cache_limit())
    return local


def _cache_parts(rel: str) -> list[str]:
    """The copy's path under its digest folder: the source-relative path itself, so that
    ``path[:-len(rel)]`` is a root and readers that check or parse the relative path work (a path
    with ``..``, an absolute one or an empty one keeps only its file name)."""
    parts = [p for p in rel.replace("\\", "/").split("/") if p not in ("", ".")]
    if not parts or ".." in parts or rel.startswith("/"):
        return [os.path.basename(rel) or "file"]
    return parts


def cache_limit() -> int:
    """The cache's size bound in bytes (``$MOTIONPIPE_SOURCE_CACHE_BYTES``, default 20 GiB)."""
    text = os.environ.get("MOTIONPIPE_SOURCE_CACHE_BYTES", "")
    try:
        return int(text) if text else DEFAULT_CACHE_BYTES
    except ValueError:
        raise SourceError(f"MOTIONPIPE_SOURCE_CACHE_BYTES must be a number of bytes, got {text!r}") from None


def _touch(path: str) -> None:
    try:
        os.utime(path)
    except OSError:  # read-only cache or a racing trim: the copy is still verified on use
        pass


def trim_cache(root: str, limit: int, now: float | None = None) -> int:
    """Delete least recently used copies until ``root`` holds at most ``limit`` bytes (copies used
    in the last :data:`CACHE_GRACE_S` seconds stay); returns the bytes freed."""
    import time

    entries = []  # (mtime, size, path)
    for prefix in os.scandir(root):
        if not prefix.is_dir(follow_symlinks=False):
            continue
        for digest in os.scandir(prefix.path):
            if not digest.is_dir(follow_symlinks=False):
                continue
            for folder, _, names in os.walk(digest.path):
                for name in names:
                    if not name.endswith(".part"):
                        path = os.path.join(folder, name)
                        st = os.lstat(path)
                        entries.append((st.st_mtime, st.st_size, path))
    total = sum(size for _, size, _ in entries)
    if total <= limit:
        return 0
    cutoff = (time.time() if now is None else now) - CACHE_GRACE_S
    freed = 0
    for mtime, size, path in sorted(entries):
        if total - freed <= limit or mtime > cutoff:
            break
        try:
            os.unlink(path)
        except OSError:  # gone already
            pass
        folder = os.path.dirname(path)
        while len(folder) > len(root) + 3:  # empty folders up to the <ab> prefix go too
            try:
                os.rmdir(folder)
            except OSError:  # not empty: another name of the same bytes
                break
            folder = os.path.dirname(folder)
        freed += size
    return freed
