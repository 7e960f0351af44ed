"""PyTorch datasets over a shard set (``stages/shards/format.py``): random access and streaming.

Import this from training scripts (it imports torch at module level; the CLI never imports it)::

    from stages.shards.torch_data import ShardMapDataset, ShardIterableDataset, collate_padded

* ``ShardMapDataset``: map-style, random access through the ``shard-XXXXX.idx.json`` offsets
  (one ``pread`` per sample on uncompressed shards; ``.tar.zst`` shards go through ``ShardSet``).
* ``ShardIterableDataset``: sequential streaming through ``ShardSet.iter_shard``, split across
  distributed ranks and DataLoader workers without duplicates or gaps, shuffled per epoch.
* ``collate_padded``: pads the time axis, returns ``lengths`` and a ``mask``.

Both datasets apply the same per-sample steps (the T2M-GPT loaders' handling, humanml3d_t2mgpt.md
§5.2): keep samples with ``min_length <= length <= max_length`` (JSON ``length``), round the length
down to a multiple of ``unit_length``, take a ``window`` when longer (start by ``crop``), z-normalise
one tensor with stored stats. A random crop depends only on (seed, epoch,
sample index), so both views and any worker layout give the same crop for the same sample. Files
are opened lazily in the process that reads them, so the datasets pickle (DataLoader workers,
"fork" or "spawn").
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch  # this module is for training scripts; nothing in the CLI imports it
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from stages.shards.format import ShardError, ShardSet

CROPS = ("random", "start", "center")
PARTITIONS = ("auto", "shards", "samples")
_MASK64 = (1 << 64) - 1


# -- per-sample steps ------------------------------------------------------------------------------

def _mix64(*values: int) -> int:
    """A splitmix64-style hash of integers: the same value in every process, run and platform."""
    h = 0x9E3779B97F4A7C15
    for v in values:
        h = ((h ^ (v & _MASK64)) * 0xBF58476D1CE4E5B9) & _MASK64
        h ^= h >> 31
        h = (h * 0x94D049BB133111EB) & _MASK64
        h ^= h >> 29
    return h


def _stats_names(prefix: str, names: tuple[str, str]) -> tuple[str, str]:
    """``""`` -> ("mean", "std"); ``"t2m"`` or ``"t2m_"`` -> ("t2m_mean", "t2m_std")."""
    if prefix and not prefix.endswith("_"):
        prefix += "_"
    return prefix + names[0], prefix + names[1]


class _ShardView:
    """Options and per-sample processing shared by the map-style and the iterable dataset.

    ``tensors``: the declared tensors to load (default all). ``window``/``crop``/``unit_length``:
    see :meth:`crop_window`; ``window="view"`` takes the window and unit length the view declares
    (``shards.json`` ``dataset.windowing``); tensors whose declared first axis is variable are cut
    together.
    ``min_length``/``max_length``: inclusive bounds on the JSON ``length``. ``normalize``: a stats
    prefix (``""`` or ``True``: ``mean``/``std``; ``"t2m"``: ``t2m_mean``/``t2m_std``; suffixes from
    ``stats_names``) applied as ``(x - mean) / std`` to ``normalize_tensor``. ``transform``: called
    on each finished sample dict.
    """

    def __init__(self, root, split: str | None, *, tensors: Sequence[str] | None = None,
                 window: int | str | None = None, crop: str = "random", unit_length: int = 1,
                 min_length: int = 1, max_length: int | None = None, normalize: str | bool | None = None,
                 normalize_tensor: str = "motion",
                 stats_names: tuple[str, str] = ("mean", "std"), seed: int = 0,
                 transform: Callable[[dict], dict] | None = None):
        self.root = Path(root)
        self.split = split
        shards = ShardSet(self.root, split)
        declared = shards.manifest["dataset"]["tensors"]
        self.tensors = tuple(declared) if tensors is None else tuple(tensors)
        for name in self.tensors:
            if name not in declared:
                raise ValueError(f"{self.root / 'shards.json'}: no tensor {name!r} (declared: {sorted(declared)})")
        # tensors whose first axis is the (variable) time axis are cropped together
        self.time_tensors = tuple(n for n in self.tensors
                                  if declared[n].get("shape") and declared[n]["shape"][0] is None)
        if window == "view":  # the view's declared defaults (shards.json dataset.windowing)
            windowing = shards.manifest["dataset"].get("windowing") or {}
            window = windowing.get("window")
            unit_length = windowing.get("unit_length", unit_length)
        if crop not in CROPS:
            raise ValueError(f"crop must be one of {CROPS}, not {crop!r}")
        if window is not None and int(window) < 1:
            raise ValueError(f"window must be a positive number of frames, not {window!r}")
        if int(unit_length) < 1:
            raise ValueError(f"unit_length must be >= 1, not {unit_length!r}")
        self.window = None if window is None else int(window)
        self.crop = crop
        self.unit_length = int(unit_length)
        self.min_length = int(min_length)
        self.max_length = None if max_length is None else int(max_length)
        self.seed = int(seed)
        self.transform = transform
        self.epoch = 0
        self.normalize_tensor = normalize_tensor
        self._norm: tuple[np.ndarray, np.ndarray] | None = None
        if normalize is True:  # the unprefixed stats
            normalize = ""
        if normalize is not None and normalize is not False:
            self._norm = self._load_stats(shards, normalize, normalize_tensor, stats_names, declared)
        self.sample_counts = [int(c) for c in shards.shard_sample_counts()]
        self.shard_offsets = np.concatenate([[0], np.cumsum(self.sample_counts, dtype=np.int64)])
        self._set: ShardSet | None = shards  # per process, see _shard_set
        self._set_pid: int | None = os.getpid()

    def _load_stats(self, shards: ShardSet, prefix: str, tensor: str, names: tuple[str, str],
                    declared: dict) -> tuple[np.ndarray, np.ndarray]:
        mean_name, std_name = _stats_names(prefix, names)
        stats = shards.stats
        where = self.root / "shards.json"
        for name in (mean_name, std_name):
            if name not in stats:
                raise ValueError(f"{where}: normalize={prefix!r} needs stats {name!r} (stored: {sorted(stats)})")
        if tensor not in self.tensors:
            raise ValueError(f"{where}: normalize_tensor {tensor!r} is not among the loaded tensors {self.tensors}")
        mean, std = (np.asarray(stats[n], np.float64) for n in (mean_name, std_name))
        if not (np.all(np.isfinite(std)) and np.all(std > 0) and np.all(np.isfinite(mean))):
            raise ValueError(f"{where}: stats {std_name!r} must be finite and > 0 (and {mean_name!r} finite)")
        trailing = tuple(declared[tensor].get("shape") or ())[1:]
        if None not in trailing:
            try:
                np.broadcast_shapes(mean.shape, std.shape, trailing)
            except ValueError:
                raise ValueError(f"{where}: stats {mean_name!r} {mean.shape} / {std_name!r} {std.shape} do not "
                                 f"broadcast against tensor {tensor!r} frames {trailing}") from None
        dtype = np.dtype(declared[tensor]["dtype"])
        dtype = dtype if dtype.kind == "f" else np.dtype(np.float32)
        return mean.astype(dtype), std.astype(dtype)

    def _filters_lengths(self) -> bool:
        return self.min_length > 0 or self.max_length is not None

    # -- state ---------------------------------------------------------------------------------
    def set_epoch(self, epoch: int) -> None:
        """Select the epoch's random crops (and, when streaming, its order)."""
        self.epoch = int(epoch)

    def _shard_set(self) -> ShardSet:
        """The ``ShardSet`` of this process (a forked or unpickled copy opens its own)."""
        if self._set is None or self._set_pid != os.getpid():
            self._set = ShardSet(self.root, self.split)
            self._set_pid = os.getpid()
        return self._set

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_set"] = None
        state["_set_pid"] = None
        return state

    # -- one sample ----------------------------------------------------------------------------
    def crop_window(self, index: int, frames: int) -> tuple[int, int]:
        """(start, length) kept of a sample of ``frames`` frames (the shortest time tensor): length =
        ``frames`` rounded down to a multiple of ``unit_length``, at most ``window``; start 0
        (``"start"``), ``slack // 2`` (``"center"``) or a hash of (seed, epoch, index) mod slack + 1
        (``"random"``), where slack = frames - length."""
        length = (frames // self.unit_length) * self.unit_length
        if self.window is not None:
            length = min(length, self.window)
        slack = frames - length
        if slack <= 0 or self.crop == "start":
            return 0, length
        if self.crop == "center":
            return slack // 2, length
        return _mix64(self.seed, self.epoch, index) % (slack + 1), length

    def _finish(self, index: int, key: str, arrays: dict[str, np.ndarray], meta: dict) -> dict:
        """Crop, normalise and convert one decoded sample to the returned dict."""
        if self.time_tensors:
            frames = min(arrays[n].shape[0] for n in self.time_tensors)
            start, length = self.crop_window(index, frames)
            for name in self.time_tensors:
                arrays[name] = arrays[name][start:start + length]
        else:
            start, length = 0, int(meta.get("length", 0))
        if self._norm is not None:
            mean, std = self._norm
            x = arrays[self.normalize_tensor]
            if x.dtype == mean.dtype and x.flags.writeable:  # our own fresh buffer: in place
                np.divide(np.subtract(x, mean, out=x), std, out=x)
            else:
                arrays[self.normalize_tensor] = (x - mean) / std
        out: dict[str, Any] = {}
        for name in self.tensors:
            arr = arrays[name]
            if not arr.flags.writeable:  # torch.from_numpy warns on read-only memory
                arr = arr.copy()
            out[name] = torch.from_numpy(arr)
        out["json"] = meta
        out["length"] = length
        out["start"] = start
        out["__key__"] = key
        return self.transform(out) if self.transform is not None else out


# -- random access ---------------------------------------------------------------------------------

_NPY_MAGIC = b"\x93NUMPY"
_NPY_HEADER = re.compile(rb"'descr':\s*'([^']+)',\s*'fortran_order':\s*(True|False),\s*'shape':\s*\(([^)]*)\)")
_DTYPES: dict[bytes, np.dtype] = {}


def _decode_npy(buf: bytearray, offset: int, size: int, shard: str, member: str) -> np.ndarray:
    """The array of an ``np.save`` member in ``buf[offset:offset+size]``, without copying."""
    view = memoryview(buf)[offset:offset + size]
    if size < 10 or view[:6] != _NPY_MAGIC:
        raise ShardError(shard, "not .npy bytes", member)
    if view[6] == 1:
        start, header_len = 10, int.from_bytes(view[8:10], "little")
    else:
        start, header_len = 12, int.from_bytes(view[8:12], "little")
    match = _NPY_HEADER.search(bytes(view[start:start + header_len]))
    if match is None:  # an unusual header (structured dtype, ...): numpy's own reader
        import io

        try:
            return np.load(io.BytesIO(bytes(view)), allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise ShardError(shard, f"cannot decode: {exc}", member) from None
    dtype = _DTYPES.get(match[1])
    if dtype is None:
        dtype = _DTYPES.setdefault(match[1], np.dtype(match[1].decode()))
    shape = tuple(int(d) for d in match[3].split(b",") if d.strip())
    count = math.prod(shape)
    data = start + header_len
    if size - data != count * dtype.itemsize or dtype.hasobject:
        raise ShardError(shard, f"{size - data} data bytes for shape {list(shape)} of {dtype}", member)
    if count == 0:
        return np.empty(shape, dtype)
    arr = np.frombuffer(buf, dtype, count, offset + data)
    return arr.reshape(shape, order="F" if match[2] == b"True" else "C")


def _plan_read(shard: int, spans: list[tuple[int, int]]) -> tuple[int, int, int, tuple]:
    """(shard, start, bytes, spans relative to start) of one sample's selected members: one read
    of ``bytes`` at ``start``, or ``bytes == 0`` for one read per member when a skipped large
    member lies between them."""
    start = min(o for o, _ in spans)
    end = max(o + s for o, s in spans)
    single = end - start <= 2 * sum(s for _, s in spans) + 4096
    return shard, start, (end - start) if single else 0, tuple((o - start, s) for o, s in spans)


class ShardMapDataset(_ShardView, Dataset):
    """Map-style view of one split (``split=None``: all splits in manifest order).

    ``ds[i]`` -> ``{<tensor>: torch.Tensor, "json": dict, "length": int, "start": int, "__key__":
    clip_id}``; ``i`` counts the samples kept by ``min_length <= length <= max_length`` (JSON
    ``length``, read from the index
    when it carries one, else from the JSON members, at construction). ``sample_index(i)`` is the
    sample's position in the split, which keys its random crop.
    """

    def __init__(self, root, split: str | None, **options):
        super().__init__(root, split, **options)
        splits = self._shard_set().manifest["splits"]  # ShardSet refused an unknown split
        entries = [e for s in ([split] if split is not None else list(splits)) for e in splits[s]]
        self._paths = [str(self.root / e["path"]) for e in entries]
        self._compressed = [e.get("compression", "none") != "none" for e in entries]
        members = [f"{n}.npy" for n in self.tensors] + ["json"]
        self._fds: dict[int, int] = {}
        self._fds_pid = os.getpid()
        keys, index_keys, reads, index_lengths = [], [], [], []
        for j, entry in enumerate(entries):
            index_path = self.root / entry["index"]
            try:
                index = json.loads(index_path.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"{index_path}: cannot read the shard index ({exc})") from None
            for s in index["samples"]:
                try:
                    spans = [(int(s["members"][m][0]), int(s["members"][m][1])) for m in members]
                except KeyError as exc:
                    raise ShardError(index_path, f"sample {s.get('clip_id')!r} lacks a member", str(exc)) from None
                reads.append(_plan_read(j, spans))
                keys.append(s["clip_id"])
                index_keys.append(s["key"])
                index_lengths.append(s.get("length"))
            if len(index["samples"]) != self.sample_counts[j]:
                raise ShardError(index_path, f"{len(index['samples'])} samples, shards.json says "
                                             f"{self.sample_counts[j]}")
        self._keys = keys
        self._index_keys = index_keys  # escaped tar keys, for error messages
        declared = self._shard_set().manifest["dataset"]["tensors"]
        self._specs = [(n, np.dtype(declared[n]["dtype"]), tuple(declared[n]["shape"])) for n in self.tensors]
        self._reads = reads  # per sample: (shard, start, bytes, member spans), see _plan_read
        self._lengths: np.ndarray | None = None
        if None not in index_lengths:
            self._lengths = np.asarray(index_lengths, np.int64)
        keep = np.arange(len(keys))
        if self._filters_lengths() and len(keys):
            lengths = self.lengths
            upper = np.iinfo(np.int64).max if self.max_length is None else self.max_length
            keep = keep[(lengths >= self.min_length) & (lengths <= upper)]
        self._keep = keep.tolist()
        self._set = None  # nothing stays open after construction

    # -- lengths ---------------------------------------------------------------------------------
    @property
    def lengths(self) -> np.ndarray:
        """JSON ``length`` of every sample of the split (before ``min_length``), int64."""
        if self._lengths is None:
            lengths = np.empty(len(self._keys), np.int64)
            for i in range(len(self._keys)):
                lengths[i] = self._meta(i).get("length", -1)
            if np.any(lengths < 0):
                bad = self._keys[int(np.argmax(lengths < 0))]
                raise ValueError(f"{self.root}: sample {bad!r} has no JSON 'length'")
            self._lengths = lengths
            self._close()
        return self._lengths

    def _meta(self, g: int) -> dict:
        j, start, _, spans = self._reads[g]
        if self._compressed[j]:
            return self._shard_set().sample(g)["json"]
        offset, size = spans[-1]
        return json.loads(bytes(self._read(j, start + offset, size)))

    # -- files -----------------------------------------------------------------------------------
    def _fd(self, j: int) -> int:
        if self._fds_pid != os.getpid():  # a forked copy: its own descriptors
            self._fds, self._fds_pid = {}, os.getpid()
        fd = self._fds.get(j)
        if fd is None:
            try:
                fd = self._fds[j] = os.open(self._paths[j], os.O_RDONLY)
            except OSError as exc:
                raise ShardError(self._paths[j], f"cannot open the shard ({exc.strerror})") from None
        return fd

    def _read(self, j: int, offset: int, size: int) -> bytearray:
        buf = bytearray(size)
        got = os.preadv(self._fd(j), [buf], offset)
        if got != size:
            raise ShardError(self._paths[j], f"truncated: wanted {size} bytes at offset {offset}, got {got}")
        return buf

    def _close(self) -> None:
        if getattr(self, "_fds_pid", None) == os.getpid():
            for fd in self._fds.values():
                os.close(fd)
        self._fds = {}

    def __del__(self):
        try:
            self._close()
        except Exception:  # interpreter shutdown
            pass

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["_fds"] = {}
        state["_fds_pid"] = None
        return state

    # -- access ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._keep)

    def keys(self) -> list[str]:
        """Clip ids of the kept samples, in order."""
        return [self._keys[g] for g in self._keep]

    def sample_index(self, i: int) -> int:
        """Position in the split of the ``i``-th kept sample."""
        return self._keep[i]

    def __getitems__(self, indices: Sequence[int]) -> list[dict]:
        """A batch (what ``DataLoader`` calls with a batch sampler): first asks the kernel to read
        every sample's bytes ahead (``POSIX_FADV_WILLNEED``, so reads overlap), then decodes them."""
        if hasattr(os, "posix_fadvise"):
            n = len(self._keep)
            for i in indices:
                if -n <= i < n:
                    j, start, nbytes, spans = self._reads[self._keep[i]]
                    if not self._compressed[j]:
                        span = nbytes or max(o + s for o, s in spans)
                        os.posix_fadvise(self._fd(j), start, span, os.POSIX_FADV_WILLNEED)
        return [self[i] for i in indices]

    def __getitem__(self, i: int) -> dict:
        n = len(self._keep)
        if not -n <= i < n:
            raise IndexError(f"sample {i} out of range for {n} samples")
        g = self._keep[i]
        key = self._keys[g]
        j, start, nbytes, spans = self._reads[g]
        if self._compressed[j]:
            sample = self._shard_set().sample(g)
            arrays = {name: sample[name] for name in self.tensors}
            return self._finish(g, key, arrays, sample["json"])
        if nbytes:  # one read covers the members (and the tar headers between them)
            buf = self._read(j, start, nbytes)
            parts = [(buf, o, s) for o, s in spans]
        else:
            parts = [(self._read(j, start + o, s), 0, s) for o, s in spans]
        shard, prefix = self._paths[j], self._index_keys[g]
        arrays = {}
        for (name, dtype, shape), (b, o, s) in zip(self._specs, parts):
            arr = arrays[name] = _decode_npy(b, o, s, shard, f"{prefix}.{name}.npy")
            if arr.dtype != dtype or len(arr.shape) != len(shape) or any(
                    d is not None and d != n for d, n in zip(shape, arr.shape)):
                raise ShardError(shard, f"{arr.dtype}{list(arr.shape)} is not the declared {dtype}{list(shape)}",
                                 f"{prefix}.{name}.npy")
        b, o, s = parts[-1]
        try:
            meta = json.loads(bytes(memoryview(b)[o:o + s]))
        except ValueError as exc:
            raise ShardError(shard, f"cannot decode: {exc}", f"{prefix}.json") from None
        return self._finish(g, key, arrays, meta)


# -- streaming -------------------------------------------------------------------------------------

def _distributed() -> tuple[int, int]:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _buffer_shuffle(items: Iterable, size: int, rng: np.random.Generator) -> Iterator:
    """Yield ``items`` in a random order, holding at most ``size`` of them."""
    buf: list = []
    for item in items:
        if len(buf) < size:
            buf.append(item)
            continue
        k = int(rng.integers(len(buf)))
        yield buf[k]
        buf[k] = item
    for k in rng.permutation(len(buf)):
        yield buf[k]


class ShardIterableDataset(_ShardView, IterableDataset):
    """Streaming view of one split: each DataLoader worker of each rank reads its part sequentially.

    Slots: ``slots = world_size * num_workers``, ``slot = rank * num_workers + worker``. With at
    least as many shards as slots (``partition="auto"`` or ``"shards"``), the shard list (permuted
    by (seed, epoch) when ``shuffle``) is dealt round-robin: slot ``s`` reads shards ``s, s +
    slots, ...`` of it, so slots may differ by up to one shard of samples. With fewer shards
    (``"auto"`` or ``"samples"``), every slot streams all shards and keeps the ``i``-th sample that
    passes the length bounds when ``i % slots == slot`` (balanced to one sample, but each slot decodes
    every sample). Then a ``shuffle_buffer`` shuffle seeded by (seed, epoch, slot, slots).
    ``verify`` (default) has ``iter_shard`` check each shard's sha256 before streaming it.
    ``rank``/``world_size`` default to ``torch.distributed`` when it is initialised, else 0/1.
    """

    def __init__(self, root, split: str, *, shuffle: bool = True, shuffle_buffer: int = 512,
                 rank: int | None = None, world_size: int | None = None, partition: str = "auto",
                 verify: bool = True, **options):
        if split is None:
            raise ValueError("ShardIterableDataset needs a split")
        super().__init__(root, split, **options)
        if partition not in PARTITIONS:
            raise ValueError(f"partition must be one of {PARTITIONS}, not {partition!r}")
        if rank is None or world_size is None:
            dist_rank, dist_world = _distributed()
            rank = dist_rank if rank is None else rank
            world_size = dist_world if world_size is None else world_size
        if not 0 <= int(rank) < int(world_size):
            raise ValueError(f"rank {rank} is not in [0, world_size={world_size})")
        self.rank, self.world_size = int(rank), int(world_size)
        self.shuffle = bool(shuffle)
        self.shuffle_buffer = max(1, int(shuffle_buffer))
        self.partition = partition
        self.verify = bool(verify)

    def shard_order(self) -> list[int]:
        """This epoch's shard order (the same on every rank and worker)."""
        n = len(self.sample_counts)
        if not self.shuffle:
            return list(range(n))
        rng = np.random.default_rng([self.seed & _MASK64, self.epoch & _MASK64, 0x5A4D])
        return [int(j) for j in rng.permutation(n)]

    def plan(self, worker: int = 0, num_workers: int = 1) -> tuple[list[int], tuple[int, int] | None]:
        """(shards read by this slot, ``(slot, slots)`` when samples are dealt by position, else None)."""
        slots = self.world_size * num_workers
        slot = self.rank * num_workers + worker
        order = self.shard_order()
        by_shard = self.partition == "shards" or (self.partition == "auto" and len(order) >= slots)
        return (order[slot::slots], None) if by_shard else (order, (slot, slots))

    def __iter__(self) -> Iterator[dict]:
        info = get_worker_info()
        return self.iter_slot(info.id, info.num_workers) if info is not None else self.iter_slot()

    def iter_slot(self, worker: int = 0, num_workers: int = 1) -> Iterator[dict]:
        """The samples of worker ``worker`` of ``num_workers`` on this rank, in this epoch's order."""
        shards, dealt = self.plan(worker, num_workers)
        stream = self._stream(shards, dealt)
        if not self.shuffle:
            return stream
        slot = self.rank * num_workers + worker
        rng = np.random.default_rng([self.seed & _MASK64, self.epoch & _MASK64, slot, self.world_size * num_workers])
        return _buffer_shuffle(stream, self.shuffle_buffer, rng)

    def _stream(self, shards: list[int], dealt: tuple[int, int] | None) -> Iterator[dict]:
        reader = self._shard_set()
        kept = 0
        for j in shards:
            base = int(self.shard_offsets[j])
            samples = reader.iter_shard(j) if self.verify else reader.iter_shard(j, verify=False)
            for pos, sample in enumerate(samples):
                meta = sample["json"]
                if self._filters_lengths():
                    if "length" not in meta:
                        raise ValueError(f"{reader.shard_paths()[j]}: sample {sample['__key__']!r} has no JSON "
                                         f"'length' (needed by min_length/max_length)")
                    length = int(meta["length"])
                    if length < self.min_length or (self.max_length is not None and length > self.max_length):
                        continue
                kept += 1
                if dealt is not None and (kept - 1) % dealt[1] != dealt[0]:
                    continue
                arrays = {name: sample[name] for name in self.tensors}
                yield self._finish(base + pos, sample["__key__"], arrays, meta)


# -- batching --------------------------------------------------------------------------------------

def collate_padded(batch: Sequence[dict], pad_value: float = 0.0) -> dict:
    """Batch sample dicts: tensors of equal shape are stacked, tensors that differ in axis 0 are
    padded with ``pad_value`` to the longest; ``lengths`` (LongTensor B), ``mask`` (bool B x T,
    T = max length), ``keys`` and ``json`` lists; other ints/floats become tensors, the rest lists."""
    if not batch:
        raise ValueError("collate_padded: empty batch")
    lengths = torch.as_tensor([int(s["length"]) for s in batch], dtype=torch.long)
    out: dict[str, Any] = {"lengths": lengths,
                           "mask": torch.arange(int(lengths.max())) < lengths[:, None],
                           "keys": [s["__key__"] for s in batch], "json": [s["json"] for s in batch]}
    for name, first in batch[0].items():
        if name in ("length", "__key__", "json"):
            continue
        values = [s[name] for s in batch]
        if isinstance(first, torch.Tensor):
            out[name] = _stack_padded(name, values, pad_value)
        elif isinstance(first, (bool, int, float)):
            out[name] = torch.as_tensor(values)
        else:
            out[name] = values
    return out


def _stack_padded(name: str, values: list, pad_value: float):
    shapes = {tuple(v.shape) for v in values}
    if len(shapes) == 1:
        return torch.stack(values)
    if len({s[1:] for s in shapes}) != 1 or any(len(s) == 0 for s in shapes):
        raise ValueError(f"collate_padded: tensor {name!r} shapes {sorted(shapes)} differ beyond axis 0")
    longest = max(s[0] for s in shapes)
    first = values[0]
    fill = bool(pad_value) if first.dtype == torch.bool else pad_value
    if not first.dtype.is_floating_point and first.dtype != torch.bool:
        fill = int(pad_value)
    out = torch.full((len(values), longest, *first.shape[1:]), fill, dtype=first.dtype)
    for b, v in enumerate(values):
        out[b, :v.shape[0]] = v
    return out
