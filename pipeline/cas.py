"""Content-addressed blob store: ``cas/<ab>/<sha256>``.

Writes go to a temporary file under ``tmp/``, are fsynced, then renamed into place, so a
partial blob is never visible under its digest. Blobs are immutable and deduplicated. This is the
local store; ``storage.FsspecBlobStore`` has the same methods on fsspec URLs.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import secrets
from pathlib import Path

from .digest import file_sha256


class BlobStore:
    """A folder of immutable blobs named by the sha256 of their bytes."""

    def __init__(self, root: Path | str):
        self.root = Path(root)
        self.cas = self.root / "cas"
        self.tmp = self.root / "tmp"
        self._cas = str(self.cas)
        self._tmp = str(self.tmp)
        self._made: set[str] = set()  # prefix folders known to exist
        self._count = itertools.count()
        self._token = secrets.token_hex(4)  # temp names stay unique even if a pid is reused

    @property
    def location(self) -> str:
        """What travels to workers in ``Batch.store`` (``storage.open_blob_store`` reopens it)."""
        return str(self.root)

    def ensure(self) -> None:
        self.cas.mkdir(parents=True, exist_ok=True)
        self.tmp.mkdir(parents=True, exist_ok=True)

    def _path(self, digest: str) -> str:
        return os.path.join(self._cas, digest[:2], digest)

    def path(self, digest: str) -> Path:
        return Path(self._path(digest))

    def exists(self, digest: str) -> bool:
        return os.path.isfile(self._path(digest))

    def put(self, data: bytes) -> str:
        """Store bytes; return their digest. Atomic and idempotent."""
        digest = hashlib.sha256(data).hexdigest()
        final = self._path(digest)
        if os.path.isfile(final):
            return digest
        try:
            self._publish(digest, final, data)
        except FileNotFoundError:
            if not self._made:
                raise
            self._made.clear()  # folders removed since they were cached (a long-lived Dask worker's store)
            self._publish(digest, final, data)
        return digest

    def _publish(self, digest: str, final: str, data: bytes) -> None:
        prefix = digest[:2]
        if prefix not in self._made:
            os.makedirs(os.path.join(self._cas, prefix), exist_ok=True)
            os.makedirs(self._tmp, exist_ok=True)
            self._made.add(prefix)
        # Unique among concurrent writers: pid, a per-instance token and a counter.
        tmp_name = os.path.join(self._tmp, f"{digest[:16]}.{os.getpid()}.{self._token}.{next(self._count)}")
        fd = os.open(tmp_name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp_name, final)
        except BaseException:
            try:
                os.unlink(tmp_name)
            except FileNotFoundError:
                pass
            raise

    def get(self, digest: str) -> bytes:
        try:
            with open(self._path(digest), "rb") as f:
                return f.read()
        except FileNotFoundError:
            raise FileNotFoundError(f"blob {digest} is missing from {self.cas}") from None

    def digests(self) -> list[str]:
        """Every stored digest, sorted."""
        return sorted(self.digest_set())

    def digest_set(self) -> set[str]:
        """Every stored digest as a set, built at C speed (one listdir per prefix folder)."""
        found: set[str] = set()
        if self.cas.is_dir():
            for prefix in os.listdir(self._cas):
                folder = os.path.join(self._cas, prefix)
                if os.path.isdir(folder):
                    found.update(os.listdir(folder))
        return found

    def signature(self) -> str:
        """A digest of the blob folders' modification times: it changes whenever a blob is added or
        removed, and costs ~257 ``stat`` calls however many blobs there are."""
        h = hashlib.sha256()
        if self.cas.is_dir():
            h.update(str(os.stat(self._cas).st_mtime_ns).encode())
            for prefix in sorted(os.listdir(self._cas)):
                h.update(f"{prefix}:{os.stat(os.path.join(self._cas, prefix)).st_mtime_ns};".encode())
        return h.hexdigest()

    def verify(self, digest: str) -> str | None:
        """Re-hash one blob; return the actual digest when it differs, else None."""
        actual = file_sha256(str(self.path(digest)))
        return None if actual == digest else actual

    def delete(self, digest: str) -> int:
        """Remove one blob; return the bytes freed."""
        path = self.path(digest)
        try:
            size = path.stat().st_size
            path.unlink()
            return size
        except FileNotFoundError:
            return 0

    # -- sharing one blob folder between workspaces (see pipeline.upkeep.gc) --------------------
    def write_refs(self, name: str, digests: set[str]) -> None:
        """Publish the digests workspace ``name`` references (``refs/<name>.txt``, atomically)."""
        folder = self.root / "refs"
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{name}.{os.getpid()}.{self._token}"
        tmp.write_text("".join(f"{d}\n" for d in sorted(digests)))
        os.replace(tmp, folder / f"{name}.txt")

    def read_refs(self, exclude: str) -> tuple[int, set[str]]:
        """(how many other workspaces published refs, the union of their digests)."""
        folder = self.root / "refs"
        found: set[str] = set()
        others = 0
        for path in sorted(folder.glob("*.txt")) if folder.is_dir() else []:
            if path.stem != exclude:
                others += 1
                found.update(path.read_text().split())
        return others, found

    def recent(self, seconds: float) -> set[str]:
        """Digests of blobs written in the last ``seconds`` seconds."""
        import time

        cutoff = time.time() - seconds
        found: set[str] = set()
        if self.cas.is_dir():
            for prefix in os.scandir(self._cas):
                if prefix.is_dir():
                    for entry in os.scandir(prefix.path):
                        if entry.stat().st_mtime >= cutoff:
                            found.add(entry.name)
        return found

    def clear_tmp(self) -> int:
        """Drop temporary files left by killed writers (call only under the run lock)."""
        removed = 0
        if self.tmp.is_dir():
            for entry in os.scandir(self.tmp):
                try:
                    os.unlink(entry.path)
                    removed += 1
                except FileNotFoundError:
                    pass
        return removed
