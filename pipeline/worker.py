"""What runs on a worker: load a batch's inputs from the blob store, call the stage, store outputs.

Workers are stateless and never touch the manifest: they return digests, and the
coordinator records them. Everything crossing the process boundary is plain data.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Iterator

from . import faults
from .cas import BlobStore
from .codec import decode, encode
from .errors import MotionpipeError
from .source_files import SourceFile
from .stage import GLOBAL_UNIT, Notice, Stage

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS")

# An input reference: ("blob", digest) | ("file", path, rel, digest) | ("none",) | ("clips", [(clip, ref), ...])
Ref = tuple


@dataclass
class Item:
    unit: str
    key: str
    inputs: dict[str, Ref]


@dataclass
class Batch:
    stage: bytes  # the pickled Stage (a reference: see Stage.__reduce__), loaded once the import paths are set
    params: Any  # the bound params dataclass instance (pickled by reference to its class)
    store: str  # blob store path or fsspec URL (storage.open_blob_store)
    python_path: list[str]
    items: list[Item]


@dataclass
class ItemResult:
    unit: str
    key: str
    ok: bool
    seconds: float
    outputs: list[tuple[str, str, int, str]] = field(default_factory=list)  # (clip, digest, nbytes, codec)
    error_type: str = ""
    message: str = ""
    traceback: str = ""
    notices: list[str] = field(default_factory=list)  # pipeline.notice() messages of the call
    store_error: bool = False  # the blob store (or a remote source) failed, not the clip: never quarantined


class StoreUnavailable(Exception):
    """A blob-store or remote-source operation failed (unreachable, timed out, refused): the clip's
    inputs are not at fault, so the runner stops without quarantining it."""


def pin_thread_environment() -> None:
    """One BLAS/OpenMP thread: effective for libraries loaded after this call."""
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"


def _exit_with_parent(coordinator: int, poll: float = 0.5) -> None:
    while True:
        if os.getppid() != coordinator:  # the coordinator died (SIGKILL): nobody will collect our results
            os._exit(0)
        time.sleep(poll)


def init_worker(coordinator: int | None = None) -> None:
    """Process initialiser: one BLAS/OpenMP/torch thread per worker, set before numpy loads;
    the worker exits on its own when the coordinator (pid ``coordinator``) is killed."""
    pin_thread_environment()
    limit_threads()
    if coordinator is not None:
        threading.Thread(target=_exit_with_parent, args=(coordinator,), daemon=True).start()


def limit_threads() -> None:
    """Pin libraries that are already imported to one thread."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


class ClipInputs(Mapping):
    """A global/group stage's view of one port: clip id -> value, sorted, loaded on access."""

    def __init__(self, store: BlobStore, refs: list[tuple[str, Ref]]):
        self._store = store
        self._refs = dict(refs)
        self._order = sorted(self._refs)

    def __getitem__(self, clip: str) -> Any:
        return _resolve(self._store, self._refs[clip])

    def __iter__(self) -> Iterator[str]:
        return iter(self._order)

    def __len__(self) -> int:
        return len(self._order)

    def digest(self, clip: str) -> str:
        return self._refs[clip][-1]


def _resolve(store: BlobStore, ref: Ref) -> Any:
    kind = ref[0]
    if kind == "blob":
        return decode(store.get(ref[1]))
    if kind == "file":
        path = ref[1]
        if "://" in path:  # a remote source: a verified local copy, so readers keep using .path
            from .remote_sources import fetch_source_file

            path = fetch_source_file(path, ref[2], ref[3])
        return SourceFile(path=path, rel=ref[2], digest=ref[3])
    if kind == "none":
        return None
    if kind == "clips":
        return ClipInputs(store, ref[1])
    raise ValueError(f"unknown input reference {ref!r}")


def _outputs(stage: Stage, unit: str, value: Any) -> Iterator[tuple[str, Any]]:
    """(clip, value) pairs of a call's result. An expand stage returns a dict of child clip id ->
    value, or an iterable of (child, value) pairs (a generator: each child is encoded and stored
    before the next is made, so a stage over a whole release never holds every child at once)."""
    if not stage.expand:
        yield unit, value
        return
    if isinstance(value, dict):
        pairs: Iterable[Any] = sorted(value.items())
    elif isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise TypeError(f"expand stage {stage.name!r} must return a dict of child clip id -> value or an "
                        f"iterable of (child, value) pairs, got {type(value).__name__}")
    else:
        pairs = value
    seen: set[str] = set()
    for pair in pairs:
        if not (isinstance(pair, tuple) and len(pair) == 2):
            raise TypeError(f"expand stage {stage.name!r} yielded {type(pair).__name__}, not a (child, value) pair")
        child = pair[0]
        if not isinstance(child, str) or not child or child == GLOBAL_UNIT:
            raise ValueError(f"expand stage {stage.name!r} returned an invalid child clip id {child!r}")
        if child in seen:
            raise ValueError(f"expand stage {stage.name!r} yielded child clip {child!r} twice")
        seen.add(child)
        yield pair


@contextlib.contextmanager
def _collecting_notices() -> Iterator[list[str]]:
    """``Notice`` warnings raised inside the block are collected (also those of a generator the
    block consumes); other warnings pass through."""
    import warnings

    notices: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", Notice)
        try:
            yield notices
        finally:
            for w in caught:
                if issubclass(w.category, Notice):
                    notices.append(str(w.message))
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _from_store(what: str, call: Any, *args: Any) -> Any:
    """``call(*args)``, with any failure of the storage layer raised as :class:`StoreUnavailable`."""
    try:
        return call(*args)
    except (StoreUnavailable, MotionpipeError):  # ours already say what is wrong (a source file changed)
        raise
    except Exception as exc:  # noqa: BLE001 - any backend error (OSError, botocore, aiohttp, ...)
        raise StoreUnavailable(f"{what}: {type(exc).__name__}: {exc}") from exc


def run_item(stage: Stage, params: Any, store: BlobStore, item: Item) -> ItemResult:
    start = time.perf_counter()
    try:
        kwargs = {port: _from_store(f"reading input {port!r}", _resolve, store, ref) for port, ref in item.inputs.items()}
        if "params" in stage.wants:
            kwargs["params"] = params
        if "clip_id" in stage.wants:
            kwargs["clip_id"] = item.unit
        if "group_id" in stage.wants:
            kwargs["group_id"] = item.unit
        produced = []
        with _collecting_notices() as notices:
            for clip, out in _outputs(stage, item.unit, stage(**kwargs)):
                stage.output.validate(out)
                data, codec = encode(out)
                del out  # a generator's child can go before the next one is made
                digest = _from_store("writing a blob", store.put, data)
                faults.checkpoint("after_blob_write")
                produced.append((clip, digest, len(data), codec))
        return ItemResult(item.unit, item.key, True, time.perf_counter() - start, outputs=sorted(produced),
                          notices=notices)
    except StoreUnavailable as exc:  # not the clip's fault: the runner stops, the clip stays to do
        return ItemResult(item.unit, item.key, False, time.perf_counter() - start, error_type="StoreUnavailable",
                          message=str(exc), traceback=traceback.format_exc(), store_error=True)
    except Exception as exc:  # a failing clip is quarantined, the run goes on
        return ItemResult(item.unit, item.key, False, time.perf_counter() - start,
                          error_type=type(exc).__name__, message=str(exc) or type(exc).__name__,
                          traceback=traceback.format_exc())


_stores: dict[str, BlobStore] = {}  # one per store location and process (keeps its folder cache)


def add_import_paths(paths: list[str]) -> None:
    for entry in reversed(paths):
        if entry not in sys.path:
            sys.path.insert(0, entry)


def open_store(location: str) -> BlobStore:
    """The (cached) blob store of a batch: a local ``BlobStore`` or an fsspec one."""
    store = _stores.get(location)
    if store is None:
        from .storage import open_blob_store

        store = _stores[location] = open_blob_store(location)  # type: ignore[assignment]
    return store


def run_batch(batch: Batch) -> list[ItemResult]:
    """Execute every item of a batch; exceptions become failed results, never escape."""
    add_import_paths(batch.python_path)
    stage = pickle.loads(batch.stage)
    limit_threads()
    store = open_store(batch.store)
    return [run_item(stage, batch.params, store, item) for item in batch.items]
