"""Blob stores behind fsspec URLs (``memory://``, ``s3://``, ``gs://``, ...), for workers on other hosts.

A plain path or a ``file://`` URL opens the local :class:`~pipeline.cas.BlobStore` (temp file,
fsync, rename). Any other URL opens an :class:`FsspecBlobStore` with the same methods and layout
(``<url>/cas/<ab>/<sha256>``, ``<url>/tmp/``). Publishing a blob is atomic on every backend:

* object stores (``s3``, ``gs``/``gcs``, ``az``/``abfs``, ``memory``): one PUT of the whole object
  is atomic (readers see all of it or nothing); after an existence check it is sent as
  ``pipe_file(..., mode="create")``, a conditional put where the backend implements it (an "already
  exists" answer is success: same key, same bytes), else a plain put; no temp key;
* everything else (``sftp``, ``hdfs``, ``webdav``, ...): write ``tmp/<name>``, then ``fs.mv`` it to
  its final key, so a partial write is never visible under a digest.

Blobs are content-addressed, so two workers publishing the same digest (a retried task) write the
same bytes: no duplicate and no partial blob can be referenced. Credentials and endpoints come from
each backend's own configuration (environment variables, ``~/.config/fsspec``, ``FSSPEC_S3_*``)
on every host; nothing secret travels with a batch.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import secrets
from typing import Any, Iterator

from .cas import BlobStore
from .errors import ConfigError

ATOMIC_PUT_PROTOCOLS = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "adl", "oss", "memory"})
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://|::")
_DIGEST = re.compile(r"^[0-9a-f]{64}$")
_CHUNK = 1 << 20


def is_url(location: str | os.PathLike) -> bool:
    """True for ``proto://...`` (and fsspec chains ``a::b://...``), False for plain paths."""
    return isinstance(location, str) and bool(_URL.search(location))


def local_path(location: str) -> str | None:
    """The local path of a plain path or ``file://`` / ``local://`` URL; None for remote URLs."""
    if not is_url(location):
        return location
    for prefix in ("file://", "local://"):
        if location.startswith(prefix):
            return location[len(prefix):] or "/"
    return None


def protocol_of(fs: Any) -> str:
    proto = fs.protocol
    return proto if isinstance(proto, str) else proto[0]


def open_blob_store(location: str | os.PathLike, **storage_options: Any) -> "BlobStore | FsspecBlobStore":
    """The blob store at a path or URL (what workers call with ``Batch.store``)."""
    location = os.fspath(location)
    path = local_path(location)
    if path is not None:
        return BlobStore(path)
    return FsspecBlobStore(location, **storage_options)


class RemoteBlobPath:
    """The ``Path``-like subset that ``verify`` / ``gc`` use on a remote blob."""

    def __init__(self, fs: Any, key: str, url: str):
        self._fs, self._key, self._url = fs, key, url

    def __str__(self) -> str:
        return self._url

    __repr__ = __str__

    def exists(self) -> bool:
        return self._fs.exists(self._key)

    def stat(self) -> os.stat_result:
        size = int(self._fs.size(self._key))
        return os.stat_result((0o100644, 0, 0, 1, 0, 0, size, 0, 0, 0))

    def read_bytes(self) -> bytes:
        return self._fs.cat_file(self._key)

    def unlink(self) -> None:
        self._fs.rm_file(self._key)


class FsspecBlobStore:
    """A content-addressed blob store on any fsspec filesystem (same methods as ``BlobStore``)."""

    def __init__(self, url: str, atomic_put: bool | None = None, **storage_options: Any):
        from fsspec.core import url_to_fs

        self.url = url.rstrip("/")
        try:
            self.fs, root = url_to_fs(self.url, **storage_options)
        except (ImportError, ValueError) as exc:  # "Install s3fs to access S3", "Protocol not known: x"
            raise ConfigError(f"store.blobs {self.url!r}: cannot open it: {exc} (its fsspec backend must be "
                              f"installed on the coordinator and every worker)") from None
        self.root = root.rstrip("/")
        self.cas = f"{self.root}/cas"
        self.tmp = f"{self.root}/tmp"
        self.protocol = protocol_of(self.fs)
        self.atomic_put = self.protocol in ATOMIC_PUT_PROTOCOLS if atomic_put is None else atomic_put
        self._made: set[str] = set()
        self._count = itertools.count()
        self._token = secrets.token_hex(4)

    @property
    def location(self) -> str:
        """What travels to workers in ``Batch.store``."""
        return self.url

    def _key(self, digest: str) -> str:
        return f"{self.cas}/{digest[:2]}/{digest}"

    def ensure(self) -> None:
        for folder in (self.cas, self.tmp):
            self.fs.makedirs(folder, exist_ok=True)

    def path(self, digest: str) -> RemoteBlobPath:
        return RemoteBlobPath(self.fs, self._key(digest), f"{self.url}/cas/{digest[:2]}/{digest}")

    def exists(self, digest: str) -> bool:
        return self.fs.isfile(self._key(digest))

    def put(self, data: bytes) -> str:
        """Store bytes; return their digest. Atomic and idempotent (see the module docstring)."""
        digest = hashlib.sha256(data).hexdigest()
        final = self._key(digest)
        if self.fs.isfile(final):
            return digest
        if self.atomic_put:
            self._conditional_put(final, data)
        else:
            self._put_via_temp(final, digest, data)
        return digest

    def _conditional_put(self, final: str, data: bytes) -> None:
        try:
            self.fs.pipe_file(final, data, mode="create")
        except (TypeError, NotImplementedError):  # a backend without conditional puts
            self.fs.pipe_file(final, data)
        except OSError:  # FileExistsError or a backend's "precondition failed": lost a race?
            if not self.fs.isfile(final):
                raise  # no: a real write error

    def _put_via_temp(self, final: str, digest: str, data: bytes) -> None:
        prefix = final.rsplit("/", 1)[0]
        if prefix not in self._made:
            self.fs.makedirs(prefix, exist_ok=True)
            self.fs.makedirs(self.tmp, exist_ok=True)
            self._made.add(prefix)
        tmp = f"{self.tmp}/{digest[:16]}.{os.getpid()}.{self._token}.{next(self._count)}"
        self.fs.pipe_file(tmp, data)
        try:
            self.fs.mv(tmp, final)
        except OSError:
            if not self.fs.isfile(final):  # not a lost race with a writer of the same blob
                raise
            self.fs.rm_file(tmp)

    def get(self, digest: str) -> bytes:
        try:
            return self.fs.cat_file(self._key(digest))
        except FileNotFoundError:
            raise FileNotFoundError(f"blob {digest} is missing from {self.url}/cas") from None

    def _listing(self, folder: str) -> list[str]:
        self.fs.invalidate_cache(folder)  # listings may be cached by the filesystem instance
        try:
            return list(self.fs.find(folder))
        except FileNotFoundError:
            return []

    def digests(self) -> list[str]:
        return sorted(self.digest_set())

    # -- sharing one bucket between workspaces (see pipeline.upkeep.gc) -------------------------
    def write_refs(self, name: str, digests: set[str]) -> None:
        """Publish the digests workspace ``name`` references (``refs/<name>.txt``; one PUT)."""
        self.fs.pipe_file(f"{self.root}/refs/{name}.txt", "".join(f"{d}\n" for d in sorted(digests)).encode())

    def read_refs(self, exclude: str) -> tuple[int, set[str]]:
        """(how many other workspaces published refs, the union of their digests)."""
        found: set[str] = set()
        others = 0
        for key in sorted(self._listing(f"{self.root}/refs")):
            name = key.rsplit("/", 1)[-1]
            if name.endswith(".txt") and name[:-4] != exclude:
                others += 1
                found.update(self.fs.cat_file(key).decode().split())
        return others, found

    def recent(self, seconds: float) -> set[str]:
        """Digests of blobs written in the last ``seconds`` seconds (from the listing's times)."""
        import datetime
        import time

        cutoff = time.time() - seconds
        self.fs.invalidate_cache(self.cas)
        try:
            listing = self.fs.find(self.cas, detail=True)
        except FileNotFoundError:
            return set()
        found: set[str] = set()
        for key, info in listing.items():
            when = info.get("LastModified") or info.get("mtime") or info.get("created")
            if isinstance(when, datetime.datetime):
                when = when.timestamp()
            name = key.rsplit("/", 1)[-1]
            if _DIGEST.match(name) and (when is None or float(when) >= cutoff):  # no time known: keep it
                found.add(name)
        return found

    def digest_set(self) -> set[str]:
        """Every stored digest (one recursive listing of ``cas/``)."""
        names = (key.rsplit("/", 1)[-1] for key in self._listing(self.cas))
        return {name for name in names if _DIGEST.match(name)}

    def signature(self) -> str:
        """Changes whenever a blob is added or removed. Object stores have no folder mtimes, so
        this hashes the listing itself (one ``find`` of ``cas/``)."""
        h = hashlib.sha256()
        for digest in self.digests():
            h.update(digest.encode())
        return h.hexdigest()

    def _chunks(self, digest: str) -> Iterator[bytes]:
        with self.fs.open(self._key(digest), "rb") as f:
            while chunk := f.read(_CHUNK):
                yield chunk

    def verify(self, digest: str) -> str | None:
        h = hashlib.sha256()
        for chunk in self._chunks(digest):
            h.update(chunk)
        actual = h.hexdigest()
        return None if actual == digest else actual

    def delete(self, digest: str) -> int:
        key = self._key(digest)
        try:
            size = int(self.fs.size(key))
            self.fs.rm_file(key)
            return size
        except FileNotFoundError:
            return 0

    def clear_tmp(self) -> int:
        """Drop temp keys left by killed writers (call only under the run lock)."""
        removed = 0
        for key in self._listing(self.tmp):
            try:
                self.fs.rm_file(key)
                removed += 1
            except FileNotFoundError:
                pass
        return removed

