"""Deterministic tar shard sets: writer, offset index, safe reader and verification.

The on-disk contract (webdataset-compatible tar shards, ``shard-XXXXX.idx.json`` offset indexes and the
``shards.json`` manifest) is described in ``docs/xpose.md`` ("Training shards"). Background on why the
tar headers are pinned and gzip is never used: ``pipeline_design_notes.md`` §3.1-§3.3.

Pure stdlib + numpy; ``zstandard`` is imported only for ``.tar.zst`` shards.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import shutil
import tarfile
import threading
from collections import OrderedDict
from pathlib import Path
from typing import IO, Iterable, Iterator

import numpy as np

MANIFEST = "shards.json"
MANIFEST_FORMAT = "motionpipe-shards"
INDEX_FORMAT = "motionpipe-shard-index"
VERSION = 1
COMPRESSIONS = {"none": ".tar", "zstd": ".tar.zst"}
ZSTD_LEVEL = 10

_SAFE_KEY_CHARS = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_KEY_RE = re.compile(r"[A-Za-z0-9_~-]+")
# lower case only: webdataset lower-cases member suffixes (``group_by_keys(lcase=True)``)
_TENSOR_RE = re.compile(r"[a-z0-9_]+")
_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")  # split, shard stem and stats names
_MEMBER_RE = re.compile(r"([A-Za-z0-9_~-]+)\.((?:[a-z0-9_]+\.npy)|json)")
_NPY_MAGIC = b"\x93NUMPY"
_HASH_CHUNK = 1 << 20


class ShardError(ValueError):
    """A shard (set) is broken or unsafe; the message names the file and the member or sample."""

    def __init__(self, shard: str | os.PathLike, reason: str, member: str | None = None):
        self.shard, self.member, self.reason = str(shard), member, reason
        where = f"{self.shard}: {member}" if member is not None else self.shard
        super().__init__(f"{where}: {reason}")


# -- keys --------------------------------------------------------------------------------------------


def escape_key(clip_id: str) -> str:
    """The webdataset-safe key of a clip id: bytes outside ``[A-Za-z0-9_-]`` become ``~XX`` (UTF-8)."""
    if not isinstance(clip_id, str) or not clip_id:
        raise ValueError(f"clip id must be a non-empty string, got {clip_id!r}")
    try:
        raw = clip_id.encode("utf-8")
    except UnicodeEncodeError as exn:
        raise ValueError(f"clip id {clip_id!r} is not valid Unicode text: {exn}") from None
    return "".join(chr(b) if b in _SAFE_KEY_CHARS else f"~{b:02X}" for b in raw)


def unescape_key(key: str) -> str:
    """Inverse of :func:`escape_key`; refuses keys that :func:`escape_key` cannot produce."""
    if not isinstance(key, str) or not _KEY_RE.fullmatch(key):
        raise ValueError(f"invalid shard key {key!r}: expected characters [A-Za-z0-9_~-]")
    out, i = bytearray(), 0
    while i < len(key):
        if key[i] == "~":
            hx = key[i + 1:i + 3]
            if len(hx) != 2 or not re.fullmatch(r"[0-9A-F]{2}", hx):
                raise ValueError(f"invalid shard key {key!r}: bad escape at position {i}")
            out.append(int(hx, 16))
            i += 3
        else:
            out.append(ord(key[i]))
            i += 1
    try:
        clip_id = out.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"invalid shard key {key!r}: escapes are not UTF-8") from None
    if escape_key(clip_id) != key:
        raise ValueError(f"invalid shard key {key!r}: not canonically escaped")
    return clip_id


# -- encoding ----------------------------------------------------------------------------------------


def _sample_json(meta: dict, what: str) -> bytes:
    try:
        text = json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as exn:
        raise ValueError(f"{what}: metadata is not plain JSON: {exn}") from None
    return text.encode("utf-8")


def canonical_json(obj) -> bytes:
    """Manifest/index JSON: sorted keys, indent 1, UTF-8, trailing newline."""
    return (json.dumps(obj, sort_keys=True, indent=1, ensure_ascii=False, allow_nan=False) + "\n").encode()


def encode_sample(clip_id: str, tensors: dict[str, np.ndarray], meta: dict) -> list[tuple[str, bytes]]:
    """Tar members of one sample: ``<key>.<tensor>.npy`` (sorted by tensor name), then ``<key>.json``.

    The JSON is ``meta`` plus ``clip_id`` (canonical: sorted keys, compact, UTF-8, no NaN).
    """
    key = escape_key(clip_id)
    if not isinstance(meta, dict):
        raise ValueError(f"clip {clip_id!r}: meta must be a dict, got {type(meta).__name__}")
    if meta.get("clip_id", clip_id) != clip_id:
        raise ValueError(f"clip {clip_id!r}: meta has a different clip_id {meta['clip_id']!r}")
    members = []
    for name in sorted(tensors):
        if not _TENSOR_RE.fullmatch(name) or name == "json":
            raise ValueError(f"clip {clip_id!r}: tensor name {name!r} must match [a-z0-9_]+ and not be 'json'")
        arr = np.asarray(tensors[name], order="C")  # (ascontiguousarray would make 0-d arrays 1-d)
        if arr.dtype.hasobject:
            raise ValueError(f"clip {clip_id!r}: tensor {name!r} has an object dtype ({arr.dtype})")
        buf = io.BytesIO()
        np.save(buf, arr, allow_pickle=False)
        members.append((f"{key}.{name}.npy", buf.getvalue()))
    members.append((f"{key}.json", _sample_json({**meta, "clip_id": clip_id}, f"clip {clip_id!r}")))
    return members


def _shard_file_name(name: str, compression: str) -> str:
    if compression not in COMPRESSIONS:
        raise ValueError(f"shard {name!r}: compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
    stem = name
    for suffix in (".tar.zst", ".tar"):
        if stem.endswith(suffix):
            if suffix != COMPRESSIONS[compression]:
                raise ValueError(f"shard {name!r}: file name does not match compression {compression!r}")
            stem = stem[:-len(suffix)]
            break
    if not _NAME_RE.fullmatch(stem):
        raise ValueError(f"shard {name!r}: the name must match [A-Za-z0-9_-]+ (plus .tar/.tar.zst)")
    return stem + COMPRESSIONS[compression]


def _split_member(name: str) -> tuple[str, str] | None:
    m = _MEMBER_RE.fullmatch(name)
    return (m.group(1), m.group(2)) if m else None


def _tar_info(name: str, size: int) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size, info.mtime, info.mode, info.type = size, 0, 0o644, tarfile.REGTYPE
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    return info


def _compress(tar_bytes: bytes) -> bytes:
    import zstandard

    cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_checksum=True, write_content_size=True, threads=0)
    return cctx.compress(tar_bytes)


def write_shard(samples: list[list[tuple[str, bytes]]], name: str, compression: str = "none") -> tuple[bytes, dict]:
    """Tar (optionally zstd) bytes of one shard and its ``idx.json`` dict.

    ``samples`` are :func:`encode_sample` outputs in increasing clip-id order; ``name`` is the shard file
    name (``shard-00000.tar`` / ``.tar.zst``; a bare stem gets the suffix of ``compression``).
    """
    file_name = _shard_file_name(name, compression)
    if not samples:
        raise ValueError(f"shard {file_name}: a shard needs at least one sample")
    buf = io.BytesIO()
    entries, prev = [], None
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for k, members in enumerate(samples):
            key, clip_id, offsets = None, None, {}
            for n, (member, data) in enumerate(members):
                parts = _split_member(member)
                if parts is None:
                    raise ValueError(f"shard {file_name}: sample {k}: bad member name {member!r}")
                if key is None:
                    key, clip_id = parts[0], unescape_key(parts[0])
                if parts[0] != key or parts[1] in offsets:
                    raise ValueError(f"shard {file_name}: sample {k}: member {member!r} does not belong here")
                if (parts[1] == "json") != (n == len(members) - 1):
                    raise ValueError(f"shard {file_name}: sample {key!r}: the .json member must come last")
                tar.addfile(_tar_info(member, len(data)), io.BytesIO(data))
                padded = -(-len(data) // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE
                offsets[parts[1]] = [tar.offset - padded, len(data)]
            if key is None:
                raise ValueError(f"shard {file_name}: sample {k} has no members")
            if prev is not None and not prev < clip_id:
                raise ValueError(f"shard {file_name}: clip {clip_id!r} after {prev!r}: samples must be in "
                                 "strictly increasing clip-id order")
            prev = clip_id
            entry = {"key": key, "clip_id": clip_id, "members": offsets}
            try:  # readers filter by length from the index, without reading the members
                length = json.loads(members[-1][1]).get("length")
            except (ValueError, AttributeError):
                length = None  # not a JSON object: the reader reports the member itself
            if isinstance(length, int):
                entry["length"] = length
            entries.append(entry)
    tar_bytes = buf.getvalue()
    stored = tar_bytes if compression == "none" else _compress(tar_bytes)
    index = {"format": INDEX_FORMAT, "version": VERSION, "shard": file_name, "compression": compression,
             "tar_bytes": len(tar_bytes), "samples": entries}
    return stored, index


# -- npy / sample decoding -----------------------------------------------------------------------------

_HEADER_CACHE: dict[bytes, tuple[np.dtype, tuple[int, ...], bool]] = {}


def _npy_header(view: memoryview) -> tuple[np.dtype, tuple[int, ...], bool, int]:
    """(dtype, shape, fortran_order, data start) of ``.npy`` bytes; refuses object dtypes."""
    if len(view) < 10 or view[:6] != _NPY_MAGIC:
        raise ValueError("not .npy bytes (bad magic)")
    major = view[6]
    if major == 1:
        end = 10 + int.from_bytes(view[8:10], "little")
    elif major in (2, 3):
        end = 12 + (int.from_bytes(view[8:12], "little") if len(view) >= 12 else 0)
    else:
        raise ValueError(f"unsupported .npy version {major}")
    if end > len(view) or end > 100_000:
        raise ValueError(".npy header runs past the member")
    header = bytes(view[:end])
    parsed = _HEADER_CACHE.get(header)
    if parsed is None:
        if major == 3:  # UTF-8 field names; np.save writes it only for such structured dtypes
            arr = np.lib.format.read_array(io.BytesIO(view), allow_pickle=False)
            return arr.dtype, arr.shape, arr.flags.f_contiguous and not arr.flags.c_contiguous, end
        read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read(io.BytesIO(header[8:]), max_header_size=100_000)
        if dtype.hasobject:
            raise ValueError(f"object dtype {dtype} in .npy (pickles are never loaded)")
        parsed = (dtype, tuple(shape), bool(fortran))
        if len(_HEADER_CACHE) > 4096:
            _HEADER_CACHE.clear()
        _HEADER_CACHE[header] = parsed
    return (*parsed, end)


def decode_npy(buf: bytes | bytearray | memoryview, start: int = 0, end: int | None = None) -> np.ndarray:
    """Array from ``.npy`` bytes ``buf[start:end]`` without pickles; exact length required.

    A writable ``bytearray`` buffer is shared (no copy); read-only bytes are copied.
    """
    view = memoryview(buf)[start:end]
    dtype, shape, fortran, head = _npy_header(view)
    count = math.prod(shape)
    if len(view) - head != count * dtype.itemsize:
        raise ValueError(f".npy data is {len(view) - head} bytes, header {dtype}{list(shape)} needs "
                         f"{count * dtype.itemsize}")
    if count == 0 or dtype.itemsize == 0:
        return np.zeros(shape, dtype=dtype, order="F" if fortran else "C")
    arr = np.frombuffer(buf, dtype=dtype, count=count, offset=start + head)
    if not arr.flags.writeable:
        arr = arr.copy()
    return arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)


def _spec_problem(dtype: np.dtype, shape: tuple[int, ...], spec: dict) -> str | None:
    if dtype != np.dtype(spec["dtype"]):
        return f"dtype {dtype} is not the declared {spec['dtype']}"
    want = spec["shape"]
    if len(want) != len(shape) or any(w is not None and w != s for w, s in zip(want, shape)):
        return f"shape {list(shape)} does not match the declared {want}"
    return None


def _decode_sample(shard, key: str, clip_id: str, parts: dict[str, tuple], tensors: dict | None) -> dict:
    """Decode and validate one sample; ``parts`` maps member suffix -> (buffer, start, end)."""
    if tensors is not None:
        want = {f"{t}.npy" for t in tensors} | {"json"}
        for missing in sorted(want - parts.keys()):
            raise ShardError(shard, f"sample {clip_id!r} lacks a declared member", f"{key}.{missing}")
        for extra in sorted(parts.keys() - want):
            raise ShardError(shard, "member of an undeclared tensor", f"{key}.{extra}")
    sample: dict = {"__key__": clip_id}
    for suffix, (buf, start, end) in parts.items():
        try:
            if suffix == "json":
                meta = json.loads(bytes(memoryview(buf)[start:end]).decode("utf-8"))
                if not isinstance(meta, dict) or meta.get("clip_id") != clip_id:
                    raise ValueError(f"JSON is not an object with clip_id {clip_id!r}")
                sample["json"] = meta
            else:
                arr = decode_npy(buf, start, end)
                problem = _spec_problem(arr.dtype, arr.shape, tensors[suffix[:-4]]) if tensors else None
                if problem:
                    raise ValueError(problem)
                sample[suffix[:-4]] = arr
        except ValueError as exn:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            raise ShardError(shard, f"cannot decode: {exn}", f"{key}.{suffix}") from None
    return sample


# -- streaming -----------------------------------------------------------------------------------------


def _member_problem(info: tarfile.TarInfo) -> str | None:
    name = info.name
    if name.startswith("/"):
        return "absolute member name"
    if ".." in name:
        return "member name contains '..'"
    if "\x00" in name or "\\" in name:
        return "member name contains a NUL or backslash"
    if info.type != tarfile.REGTYPE:
        return f"not a regular file (tar type {info.type!r})"
    if _split_member(name) is None:
        return "member name is not <key>.<tensor>.npy or <key>.json"
    return None


def iter_tar_samples(fileobj: IO[bytes], shard: str | os.PathLike, tensors: dict | None = None,
                     expected_samples: int | None = None, max_member_bytes: int | None = None) -> Iterator[dict]:
    """Stream samples from an (uncompressed) tar stream, never touching the disk.

    Members are grouped by key; a sample is yielded only after all its members are read and decoded
    (and match ``tensors``, the manifest's declared tensors). Unsafe names, non-regular members,
    truncation, bad bytes, out-of-order keys or a sample count other than ``expected_samples`` raise
    :class:`ShardError` naming ``shard`` and the member.
    """
    try:
        tar = tarfile.open(fileobj=fileobj, mode="r|")
    except ShardError:
        raise
    except Exception as exn:
        raise ShardError(shard, f"not a readable tar stream: {exn}") from None
    key = clip_id = prev = None
    parts: dict[str, tuple] = {}
    count, last = 0, None
    while True:
        try:
            info = tar.next()
        except ShardError:
            raise
        except Exception as exn:
            raise ShardError(shard, f"broken tar after member {last!r}: {exn}") from None
        if info is None:
            break
        tar.members = []  # stream mode keeps every TarInfo otherwise
        last = info.name
        problem = _member_problem(info)
        if problem is None and max_member_bytes is not None and info.size > max_member_bytes:
            problem = f"member size {info.size} exceeds the shard"
        if problem:
            raise ShardError(shard, problem, repr(info.name))
        member_key, suffix = _split_member(info.name)
        if key is not None and member_key != key:
            raise ShardError(shard, f"sample {clip_id!r} ends without its .json member", info.name)
        if key is None:
            try:
                clip_id = unescape_key(member_key)
            except ValueError as exn:
                raise ShardError(shard, str(exn), info.name) from None
            if prev is not None and not prev < clip_id:
                raise ShardError(shard, f"clip {clip_id!r} is not after {prev!r} (order/duplicate)", info.name)
            key = member_key
        if suffix in parts:
            raise ShardError(shard, "duplicate member", info.name)
        try:
            member = tar.extractfile(info)
            if info.size <= (max_member_bytes or 1 << 26):
                data = bytearray(info.size)
                got = member.readinto(data) if info.size else 0
            else:  # no bound known: never preallocate what a damaged size field claims
                data = bytearray(member.read())
                got = len(data)
        except ShardError:
            raise
        except Exception as exn:
            raise ShardError(shard, f"truncated or unreadable member data: {exn}", info.name) from None
        if got != info.size:
            raise ShardError(shard, f"truncated member data ({got} of {info.size} bytes)", info.name)
        parts[suffix] = (data, 0, info.size)
        if suffix == "json":  # the last member: the sample is complete
            sample = _decode_sample(shard, key, clip_id, parts, tensors)
            count += 1
            prev, key, parts = clip_id, None, {}
            yield sample
    if key is not None:
        raise ShardError(shard, f"truncated: sample {clip_id!r} has no .json member", last)
    if expected_samples is not None and count != expected_samples:
        raise ShardError(shard, f"truncated or damaged: {count} samples read, {expected_samples} expected",
                         repr(last))


# -- shard sets ------------------------------------------------------------------------------------------


def _safe_rel(rel) -> bool:
    return (isinstance(rel, str) and bool(rel) and not rel.startswith("/") and "\\" not in rel
            and "\x00" not in rel and all(p not in ("", ".", "..") for p in rel.split("/")))


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _decompress(data: bytes, expected: int) -> bytes:
    import zstandard

    dobj = zstandard.ZstdDecompressor().decompressobj()
    out = dobj.decompress(data)
    if not dobj.eof:
        raise ValueError("truncated zstd frame")
    if dobj.unused_data:
        raise ValueError("bytes after the zstd frame")
    if len(out) != expected:
        raise ValueError(f"decompressed to {len(out)} bytes, the index says {expected}")
    return out


def _check_view(view: dict) -> dict:
    if not isinstance(view, dict) or not isinstance(view.get("view"), str) or not view["view"]:
        raise ValueError(f"shard set view must be a dict with a 'view' name, got {view!r}")
    if not isinstance(view.get("version"), str):
        raise ValueError(f"view {view['view']!r}: 'version' must be a string")
    tensors = view.get("tensors")
    if not isinstance(tensors, dict) or not tensors:
        raise ValueError(f"view {view['view']!r}: 'tensors' must declare at least one tensor")
    for name, spec in tensors.items():
        if not _TENSOR_RE.fullmatch(name) or name == "json":
            raise ValueError(f"view {view['view']!r}: bad tensor name {name!r}")
        try:
            np.dtype(spec["dtype"])
            ok = isinstance(spec["shape"], list) and all(d is None or (isinstance(d, int) and d >= 0)
                                                         for d in spec["shape"])
        except (KeyError, TypeError):
            ok = False
        if not ok:
            raise ValueError(f"view {view['view']!r}: tensor {name!r} needs a numpy 'dtype' and a 'shape' "
                             f"list of ints/None, got {spec!r}")
    return {"description": "", **view}


def _check_shard_tensors(where: str, tar_bytes: bytes, index: dict, tensors: dict) -> None:
    want = {f"{t}.npy" for t in tensors} | {"json"}
    view = memoryview(tar_bytes)
    for s in index["samples"]:
        if set(s["members"]) != want:
            raise ValueError(f"{where}: sample {s['clip_id']!r} has members {sorted(s['members'])}, the view "
                             f"declares {sorted(want)}")
        for t, spec in tensors.items():
            off, size = s["members"][f"{t}.npy"]
            dtype, shape, _, _ = _npy_header(view[off:off + size])
            problem = _spec_problem(dtype, shape, spec)
            if problem:
                raise ValueError(f"{where}: {s['key']}.{t}.npy: {problem}")


def write_shard_set(folder, view: dict, splits: dict[str, Iterable[tuple[bytes, dict]]],
                    stats: dict[str, np.ndarray] | None = None) -> dict:
    """Write ``shards.json``, shards, indexes and stats into ``folder`` atomically; return the manifest.

    ``view`` is the manifest's ``dataset`` entry (``view``, ``version``, ``tensors``, ``description``).
    Each split's shards (any iterable of :func:`write_shard` results, consumed one at a time) must hold
    the declared tensors and continue the increasing clip-id order. The folder is built next to
    ``folder`` and renamed into place (an existing folder is replaced).
    """
    folder = Path(folder)
    dataset = _check_view(view)
    tmp = folder.parent / f".{folder.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        manifest = {"format": MANIFEST_FORMAT, "version": VERSION, "dataset": dataset, "splits": {},
                    "samples": {}, "stats": {}}
        for split in sorted(splits):
            if not _NAME_RE.fullmatch(split) or split == "stats":
                raise ValueError(f"{folder}: bad split name {split!r} (must match [A-Za-z0-9_-]+, not 'stats')")
            (tmp / split).mkdir()
            entries, prev = [], None
            for data, index in splits[split]:
                name = index.get("shard") if isinstance(index, dict) else None
                where = f"{folder}/{split}/{name}"
                if (not isinstance(name, str) or index.get("format") != INDEX_FORMAT
                        or name != _shard_file_name(name, index.get("compression", "?"))):
                    raise ValueError(f"{where}: not a write_shard index")
                if (tmp / split / name).exists():
                    raise ValueError(f"{where}: duplicate shard name in split {split!r}")
                tar_bytes = data if index["compression"] == "none" else _decompress(data, index["tar_bytes"])
                if len(tar_bytes) != index["tar_bytes"]:
                    raise ValueError(f"{where}: {len(tar_bytes)} tar bytes, the index says {index['tar_bytes']}")
                _check_shard_tensors(where, tar_bytes, index, dataset["tensors"])
                first = index["samples"][0]["clip_id"]
                if prev is not None and not prev < first:
                    raise ValueError(f"{where}: clip {first!r} after {prev!r}: shards must continue the "
                                     "increasing clip-id order")
                prev = index["samples"][-1]["clip_id"]
                idx_name = name[:-len(COMPRESSIONS[index["compression"]])] + ".idx.json"
                _write_file(tmp / split / name, data)
                _write_file(tmp / split / idx_name, canonical_json(index))
                entries.append({"path": f"{split}/{name}", "index": f"{split}/{idx_name}",
                                "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
                                "samples": len(index["samples"]), "compression": index["compression"]})
            manifest["splits"][split] = entries
            manifest["samples"][split] = sum(e["samples"] for e in entries)
        if stats:
            (tmp / "stats").mkdir()
            for name in sorted(stats):
                if not _NAME_RE.fullmatch(name):
                    raise ValueError(f"{folder}: bad stats name {name!r}")
                buf = io.BytesIO()
                np.save(buf, np.asarray(stats[name], order="C"), allow_pickle=False)
                _write_file(tmp / "stats" / f"{name}.npy", buf.getvalue())
                manifest["stats"][name] = f"stats/{name}.npy"
        _write_file(tmp / MANIFEST, canonical_json(manifest))
        old = folder.parent / f".{folder.name}.old-{os.getpid()}"
        if folder.exists():
            if not folder.is_dir():
                raise ValueError(f"{folder}: exists and is not a folder")
            os.rename(folder, old)
        try:
            os.rename(tmp, folder)
        except OSError:
            if old.exists():
                os.rename(old, folder)
            raise
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _load_json(path: Path, fmt: str) -> dict:
    try:
        obj = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ShardError(path, "missing file") from None
    except (OSError, ValueError) as exn:
        raise ShardError(path, f"unreadable JSON: {exn}") from None
    if not isinstance(obj, dict) or obj.get("format") != fmt or obj.get("version") != VERSION:
        raise ShardError(path, f"not a {fmt} version {VERSION} file")
    return obj


class ShardSet:
    """Random access (via the indexes) and streaming over one split (or all splits) of a shard set.

    Each process opens a shard file once (``os.preadv``); ``.tar.zst`` shards are decompressed whole
    on first use and kept in a two-shard LRU. Picklable (open files are not carried over).
    """

    ZSTD_CACHE = 2
    MAX_OPEN = 256

    def __init__(self, root, split: str | None = None, verify: bool = False):
        self.root = Path(root)
        if verify:
            problems = verify_shard_set(self.root)
            if problems:
                raise ShardError(self.root, f"{len(problems)} problem(s): " + "; ".join(problems[:10]))
        self.manifest = _load_json(self.root / MANIFEST, MANIFEST_FORMAT)
        splits = self.manifest.get("splits")
        if not isinstance(splits, dict) or (split is not None and split not in splits):
            raise ShardError(self.root / MANIFEST, f"no split {split!r} (splits: {sorted(splits or {})})")
        self.split = split
        self.tensors: dict = self.manifest["dataset"]["tensors"]
        self._entries = [e for s in ([split] if split is not None else list(splits)) for e in splits[s]]
        self._indexes = []
        for e in self._entries:
            for rel in (e.get("path"), e.get("index")):
                if not _safe_rel(rel):
                    raise ShardError(self.root / MANIFEST, f"unsafe path {rel!r} in the manifest")
            index = _load_json(self.root / e["index"], INDEX_FORMAT)
            if len(index.get("samples", ())) != e["samples"] or index.get("compression") != e["compression"]:
                raise ShardError(self.root / e["index"], "index does not match shards.json (samples/compression)")
            self._indexes.append(index)
        self._ends = np.cumsum([e["samples"] for e in self._entries], dtype=np.int64)
        self._stats: dict[str, np.ndarray] | None = None
        self._reset()

    def _reset(self) -> None:
        self._pid = os.getpid()
        self._files: OrderedDict[int, IO[bytes]] = OrderedDict()
        self._tars: OrderedDict[int, bytes] = OrderedDict()
        self._lock = threading.Lock()

    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_files", "_tars", "_lock", "_pid"):
            state.pop(k)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._reset()

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()
        self._tars.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- listing
    def __len__(self) -> int:
        return int(self._ends[-1]) if len(self._ends) else 0

    def keys(self) -> list[str]:
        return [s["clip_id"] for index in self._indexes for s in index["samples"]]

    def shard_paths(self) -> list[Path]:
        return [self.root / e["path"] for e in self._entries]

    def shard_sample_counts(self) -> list[int]:
        return [e["samples"] for e in self._entries]

    @property
    def stats(self) -> dict[str, np.ndarray]:
        if self._stats is None:
            stats = {}
            for name, rel in sorted(self.manifest.get("stats", {}).items()):
                if not _safe_rel(rel):
                    raise ShardError(self.root / MANIFEST, f"unsafe stats path {rel!r}")
                try:
                    stats[name] = np.load(self.root / rel, allow_pickle=False)
                except (OSError, ValueError) as exn:
                    raise ShardError(self.root / rel, f"unreadable stats array: {exn}") from None
            self._stats = stats
        return self._stats

    # -- random access
    def _file(self, j: int) -> IO[bytes]:
        if self._pid != os.getpid():  # forked (DataLoader worker): never share descriptors
            self._reset()
        f = self._files.get(j)
        if f is not None:
            self._files.move_to_end(j)
            return f
        path, entry = self.root / self._entries[j]["path"], self._entries[j]
        try:
            f = open(path, "rb", buffering=0)
        except OSError as exn:
            raise ShardError(path, f"cannot open shard: {exn}") from None
        size = os.fstat(f.fileno()).st_size
        want = entry["bytes"], self._indexes[j]["tar_bytes"] if entry["compression"] == "none" else entry["bytes"]
        if size != want[0] or size != want[1]:
            f.close()
            raise ShardError(path, f"shard is {size} bytes, shards.json/index say {want[0]}/{want[1]} (truncated?)")
        self._files[j] = f
        if len(self._files) > self.MAX_OPEN:
            self._files.popitem(last=False)[1].close()
        return f

    def _tar(self, j: int) -> bytes:
        tar = self._tars.get(j)
        if tar is None:
            f, path = self._file(j), self.root / self._entries[j]["path"]
            data = os.pread(f.fileno(), self._entries[j]["bytes"], 0)
            try:
                tar = _decompress(data, self._indexes[j]["tar_bytes"])
            except Exception as exn:
                raise ShardError(path, f"cannot decompress: {exn}") from None
            self._tars[j] = tar
            if len(self._tars) > self.ZSTD_CACHE:
                self._tars.popitem(last=False)
        else:
            self._tars.move_to_end(j)
        return tar

    def _read(self, j: int, start: int, size: int, member: str) -> bytearray:
        """``size`` bytes at ``start`` of shard ``j``'s uncompressed tar, as a fresh writable buffer."""
        if self._entries[j]["compression"] == "zstd":
            with self._lock:
                buf = bytearray(memoryview(self._tar(j))[start:start + size])
            got = len(buf)
        else:
            with self._lock:
                f = self._file(j)
            buf = bytearray(size)
            if hasattr(os, "preadv"):
                got = os.preadv(f.fileno(), [buf], start)
            else:  # pragma: no cover - platforms without preadv
                with self._lock:
                    f.seek(start)
                    got = f.readinto(buf)
        if got != size:
            raise ShardError(self.root / self._entries[j]["path"],
                             f"truncated: cannot read {size} bytes at offset {start}", member)
        return buf

    def _locate(self, i: int) -> tuple[int, int]:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"{self.root}: sample {i} out of range for {n} samples")
        i %= n
        j = int(np.searchsorted(self._ends, i, side="right"))
        return j, i - (int(self._ends[j - 1]) if j else 0)

    def sample(self, i: int) -> dict:
        """``{"__key__": clip_id, <tensor>: ndarray, ..., "json": dict}`` of sample ``i``."""
        j, local = self._locate(int(i))
        entry = self._indexes[j]["samples"][local]
        spans = entry["members"]
        try:
            start = min(o for o, _ in spans.values())
            end = max(o + s for o, s in spans.values())
        except (TypeError, ValueError):
            raise ShardError(self.root / self._entries[j]["index"], "bad member offsets", entry.get("key")) from None
        buf = self._read(j, start, end - start, f"{entry['key']}.json")
        parts = {m: (buf, o - start, o - start + s) for m, (o, s) in spans.items()}
        return _decode_sample(self.root / self._entries[j]["path"], entry["key"], entry["clip_id"], parts,
                              self.tensors)

    __getitem__ = sample

    # -- streaming
    def iter_shard(self, j: int, verify: bool = True) -> Iterator[dict]:
        """Stream shard ``j`` sequentially (no index); ``verify`` checks its sha256 before the first sample."""
        entry = self._entries[j]
        path = self.root / entry["path"]
        try:
            size = path.stat().st_size
        except OSError as exn:
            raise ShardError(path, f"cannot read shard: {exn}") from None
        if size != entry["bytes"]:
            raise ShardError(path, f"shard is {size} bytes, shards.json says {entry['bytes']} (truncated?)")
        if entry["compression"] == "none" and size != self._indexes[j]["tar_bytes"]:
            raise ShardError(path, f"shard is {size} bytes, its index says {self._indexes[j]['tar_bytes']}")
        if verify and _sha256_file(path) != entry["sha256"]:
            raise ShardError(path, "sha256 does not match shards.json (corrupted shard)")
        return self._stream(path, entry, self._indexes[j]["tar_bytes"])

    def _stream(self, path: Path, entry: dict, tar_bytes: int) -> Iterator[dict]:
        with open(path, "rb") as f:
            src = f if entry["compression"] == "none" else _ZstdReader(f, path)
            try:
                yield from iter_tar_samples(src, path, self.tensors, entry["samples"], max_member_bytes=tar_bytes)
                if isinstance(src, _ZstdReader):
                    src.finish(tar_bytes)
            except ShardError:
                raise
            except Exception as exn:  # e.g. zstd.ZstdError raised while tarfile reads the stream
                raise ShardError(path, f"cannot decompress/read: {exn}") from None


class _ZstdReader:
    """``read()`` of the decompressed single-frame ``.tar.zst``; a truncated frame or trailing bytes raise."""

    def __init__(self, f: IO[bytes], path: Path):
        import zstandard

        self._f, self._path = f, path
        self._dobj = zstandard.ZstdDecompressor().decompressobj()
        self._buf, self._pos, self._total, self._eof = b"", 0, 0, False

    def _fill(self) -> None:
        chunk = self._f.read(_HASH_CHUNK)
        if not chunk:
            if not self._dobj.eof:
                raise ShardError(self._path, "truncated zstd frame")
            self._eof = True
            return
        if self._dobj.eof:
            raise ShardError(self._path, "bytes after the zstd frame")
        out = self._dobj.decompress(chunk)
        if self._dobj.eof and self._dobj.unused_data:
            raise ShardError(self._path, "bytes after the zstd frame")
        self._buf, self._pos = self._buf[self._pos:] + out, 0
        self._total += len(out)

    def read(self, size: int = -1) -> bytes:
        while not self._eof and (size < 0 or len(self._buf) - self._pos < size):
            self._fill()
        end = len(self._buf) if size < 0 else self._pos + size
        out, self._pos = self._buf[self._pos:end], min(end, len(self._buf))
        return out

    def finish(self, tar_bytes: int) -> None:
        """Read to the end of the frame (the checksum is verified there) and check the tar size."""
        while not self._eof:
            self._fill()
            self._pos = len(self._buf)
        if self._total != tar_bytes:
            raise ShardError(self._path, f"decompressed to {self._total} bytes, the index says {tar_bytes}")


# -- verification ----------------------------------------------------------------------------------------


def _tar_members(data: bytes | None, path: Path) -> list[tarfile.TarInfo]:
    if data is None:
        with tarfile.open(path, mode="r:", format=tarfile.PAX_FORMAT) as tar:
            return tar.getmembers()
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:", format=tarfile.PAX_FORMAT) as tar:
        return tar.getmembers()


def _verify_shard(root: Path, entry: dict, problems: list[str]) -> None:
    path, idx_path = root / entry["path"], root / entry["index"]
    data = None
    if not path.is_file():
        problems.append(f"{path}: missing shard file")
    else:
        size = path.stat().st_size
        if size != entry["bytes"]:
            problems.append(f"{path}: {size} bytes, shards.json says {entry['bytes']}")
        if _sha256_file(path) != entry["sha256"]:
            problems.append(f"{path}: sha256 does not match shards.json")
    try:
        index = _load_json(idx_path, INDEX_FORMAT)
    except ShardError as exn:
        problems.append(str(exn))
        return
    if index.get("shard") != Path(entry["path"]).name or index.get("compression") != entry["compression"]:
        problems.append(f"{idx_path}: shard name/compression do not match shards.json")
    samples = index.get("samples")
    if not isinstance(samples, list) or len(samples) != entry["samples"]:
        problems.append(f"{idx_path}: {len(samples) if isinstance(samples, list) else '?'} samples, "
                        f"shards.json says {entry['samples']}")
        return
    if not path.is_file():
        return
    try:
        if entry["compression"] == "zstd":
            data = _decompress(path.read_bytes(), index.get("tar_bytes", -1))
        elif path.stat().st_size != index.get("tar_bytes"):
            problems.append(f"{idx_path}: tar_bytes {index.get('tar_bytes')} is not the shard's size")
        members = _tar_members(data, path)
    except Exception as exn:
        problems.append(f"{path}: unreadable tar: {exn}")
        return
    in_tar = {}
    for m in members:
        problem = _member_problem(m)
        if problem:
            problems.append(f"{path}: {m.name!r}: {problem}")
        in_tar[m.name] = [m.offset_data, m.size]
    listed = {}
    for s in samples:
        try:
            if escape_key(s["clip_id"]) != s["key"]:
                problems.append(f"{idx_path}: key {s['key']!r} is not the escaped clip id {s['clip_id']!r}")
            listed.update({f"{s['key']}.{m}": list(span) for m, span in s["members"].items()})
        except (KeyError, TypeError, ValueError, AttributeError) as exn:
            problems.append(f"{idx_path}: malformed sample entry {s!r}: {exn}")
    bad = [n for n in sorted(listed.keys() | in_tar.keys()) if listed.get(n) != in_tar.get(n)]
    for n in bad[:5]:
        problems.append(f"{idx_path}: member {n!r}: index says {listed.get(n)}, tar has {in_tar.get(n)}")
    if len(bad) > 5:
        problems.append(f"{idx_path}: {len(bad) - 5} more members differ between index and tar")


def verify_shard_set(root) -> list[str]:
    """Problems of a shard set (empty = OK): checksums, sizes, missing/extra files, index vs tar."""
    root = Path(root)
    try:
        manifest = _load_json(root / MANIFEST, MANIFEST_FORMAT)
    except ShardError as exn:
        return [str(exn)]
    problems: list[str] = []
    expected = {MANIFEST}
    splits = manifest.get("splits") or {}
    for split, entries in splits.items():
        total = 0
        for entry in entries:
            if not all(_safe_rel(entry.get(k)) for k in ("path", "index")):
                problems.append(f"{root / MANIFEST}: unsafe or missing path in {entry!r}")
                continue
            expected |= {entry["path"], entry["index"]}
            total += entry.get("samples", 0)
            _verify_shard(root, entry, problems)
        if manifest.get("samples", {}).get(split) != total:
            problems.append(f"{root / MANIFEST}: samples[{split!r}] is {manifest.get('samples', {}).get(split)}, "
                            f"the shards hold {total}")
    for split in set(manifest.get("samples", {})) - set(splits):
        problems.append(f"{root / MANIFEST}: samples lists unknown split {split!r}")
    for name, rel in sorted(manifest.get("stats", {}).items()):
        if not _safe_rel(rel):
            problems.append(f"{root / MANIFEST}: unsafe stats path {rel!r}")
            continue
        expected.add(rel)
        try:
            np.load(root / rel, allow_pickle=False)
        except (OSError, ValueError) as exn:
            problems.append(f"{root / rel}: unreadable stats array {name!r}: {exn}")
    for path in sorted(p for p in root.rglob("*") if p.is_file() or p.is_symlink()):
        if path.relative_to(root).as_posix() not in expected:
            problems.append(f"{path}: extra file not listed in shards.json")
    return problems
