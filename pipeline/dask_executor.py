"""The Dask executor: each batch is one Dask task, on a ``LocalCluster`` or an existing cluster.

Imported only when ``executor.kind = "dask"`` (``pip install .[dask]``). Workers run the same
``worker.run_batch`` as process workers: they read inputs from the blob store (a path or fsspec
URL every worker can reach), write blobs, and return digests; only the coordinator writes the
manifest. A plugin gives every worker the coordinator's import paths and one BLAS/torch thread.

Worker loss: the scheduler reruns a task whose worker died on another worker (up to
``distributed.scheduler.allowed-failures`` times, then ``KilledWorker``, which the runner treats like
a dead process worker). Blob writes are content-addressed and atomic, so a rerun writes the same
digests and its results are recorded once, when its future resolves.

Results are taken from ``as_completed`` as tasks finish; every :data:`WATCHDOG_S` seconds the
pending tasks are also checked directly, so a task that ended (an error such as ``KilledWorker``
after its worker died having finished it, a cancellation, a lost key) without ``as_completed``
reporting it still resolves its future: the run cannot wait forever on a result that will not come.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from concurrent.futures import CancelledError, Executor, Future
from typing import Any, Callable

from distributed import Client, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin

from .environment import environment
from .errors import ConfigError, MotionpipeError
from .worker import THREAD_VARIABLES, add_import_paths, limit_threads, pin_thread_environment

TASK_RETRIES = 1  # reruns of a task that raised outside run_item (an import error, a storage hiccup)
WATCHDOG_S = 2.0  # how often pending tasks are checked directly, in case as_completed never reports one


def _exit_when_gone(pid: int, created: float, poll: float = 0.5) -> None:
    import psutil  # a dependency of distributed

    while True:
        try:
            alive = psutil.Process(pid).create_time() == created
        except psutil.NoSuchProcess:
            alive = False
        if not alive:  # the coordinator was killed: its LocalCluster's workers go with it
            os._exit(0)
        time.sleep(poll)


def _check_address(address: str) -> None:
    """A malformed address is a config error (``Client`` would fail slowly, with a traceback)."""
    from distributed.comm import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme, _ = parse_address(address)
        get_backend(scheme)  # "unknown address scheme 'http'"
        if scheme != "inproc":  # in-process addresses have no port
            get_address_host_port(address)  # "missing port number"
    except ValueError as exc:
        raise ConfigError(f"executor.address: {exc} (expected tcp://host:port)") from None


class MotionpipeWorkerPlugin(WorkerPlugin):
    """Worker set-up: import paths, one thread per library, and (LocalCluster worker processes)
    exit when the coordinator process disappears. On an existing cluster it also checks every
    worker's environment, late joiners included: a worker whose library versions differ from the
    coordinator's is refused (closed, and its tasks rescheduled) before it runs any work."""

    name = "motionpipe"

    def __init__(self, python_path: list[str], coordinator: tuple[int, float] | None = None,
                 expected: dict[str, object] | None = None, libraries: list[str] | tuple[str, ...] = ()):
        self.python_path = list(python_path)
        self.coordinator = coordinator
        self.expected = expected
        self.libraries = list(libraries)

    def setup(self, worker: Any) -> None:
        if self.expected is not None:
            why = environment_difference(self.expected, _worker_environment(self.libraries))
            if why:
                worker._motionpipe_refused = why
                logging.getLogger("distributed.worker").error(
                    "motionpipe: refusing worker %s: environment differs from the coordinator's (%s)", worker.address, why)
                worker.loop.add_callback(worker.close, reason=f"motionpipe: environment differs ({why})")
                return
        pin_thread_environment()
        limit_threads()
        add_import_paths(self.python_path)
        if self.coordinator is not None and os.getpid() != self.coordinator[0]:
            threading.Thread(target=_exit_when_gone, args=self.coordinator, daemon=True,
                             name="motionpipe-coordinator-watch").start()


def _worker_environment(libraries: list[str]) -> dict[str, object]:
    return environment(libraries)


def environment_difference(mine: dict[str, Any], theirs: dict[str, Any]) -> str:
    """What differs between two :func:`~pipeline.environment.environment` descriptions ("" if nothing)."""
    if theirs == mine:
        return ""
    diff = sorted(k for k in mine["libraries"] if mine["libraries"][k] != theirs["libraries"].get(k))
    what = ", ".join(f"{k} {theirs['libraries'].get(k)} vs {mine['libraries'][k]}" for k in diff)
    if theirs["python"] != mine["python"] or theirs["machine"] != mine["machine"]:
        what = f"{theirs['python']}/{theirs['machine']} vs {mine['python']}/{mine['machine']}; " + what
    return what or "library set"


def _on_checked_worker(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Run ``fn`` unless this worker was refused (then the scheduler runs the task elsewhere)."""
    from distributed import Reschedule, get_worker

    if getattr(get_worker(), "_motionpipe_refused", ""):
        raise Reschedule()
    return fn(*args, **kwargs)


class DaskExecutor(Executor):
    """``concurrent.futures`` facade over a Dask client; ``shutdown`` closes what it started."""

    def __init__(self, workers: int, address: str = "", processes: bool = True,
                 python_path: list[str] | tuple[str, ...] = (), env_libraries: list[str] | tuple[str, ...] = ()):
        logging.getLogger("distributed").setLevel(logging.WARNING)
        self._cluster: LocalCluster | None = None
        self._pending: dict[str, tuple[Any, Future]] = {}  # task key -> (dask future, the future handed out)
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._wake = threading.Event()
        coordinator = None
        try:
            if address:
                _check_address(address)
                self._client = Client(address, set_as_default=False)  # distributed.comm.timeouts.connect
            else:
                self._cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=processes, scheduler_port=0,
                    dashboard_address=None, worker_dashboard_address=None, silence_logs=logging.WARNING,
                    **({"host": "127.0.0.1", "env": {v: "1" for v in THREAD_VARIABLES}} if processes else {}))
                self._client = Client(self._cluster, set_as_default=False)
                if processes:
                    import psutil

                    coordinator = (os.getpid(), psutil.Process().create_time())
        except OSError as exc:
            self.shutdown()
            raise ConfigError(f"executor.address: cannot reach the Dask scheduler {address!r}: {exc}"
                              if address else f"cannot start a Dask LocalCluster: {exc}") from None
        except BaseException:  # Ctrl-C or a dask error while starting: close what was started
            self.shutdown()
            raise
        try:
            if address:
                self._check_environment(list(env_libraries))  # a clear error before anything is set up
            expected = environment(list(env_libraries)) if address else None
            self._client.register_plugin(MotionpipeWorkerPlugin(list(python_path), coordinator, expected,
                                                                list(env_libraries)))
            self._default_workers = max(1, workers)
            # Results are gathered on the client's event loop as tasks finish, several at a time (one
            # blocking ``result()`` per task from a callback thread would serialise the round trips).
            self._done = as_completed(loop=self._client.loop, with_results=True, raise_errors=False)
            self._drainer = threading.Thread(target=self._drain, daemon=True, name="motionpipe-dask-results")
            self._drainer.start()
        except BaseException:
            self.shutdown()
            raise

    def _check_environment(self, libraries: list[str]) -> None:
        """Workers of an existing cluster must match the coordinator's environment, or cache keys lie
        (workers that join later are checked by the plugin)."""
        mine = environment(libraries)
        for worker, theirs in sorted(self._client.run(_worker_environment, libraries).items()):
            what = environment_difference(mine, theirs)
            if what:
                raise MotionpipeError(f"dask worker {worker}: environment differs from the coordinator's "
                                      f"({what}); install the same requirements.lock on every worker")

    def lost(self) -> str:
        """Why the cluster is unusable ("" while the client is connected to its scheduler)."""
        status = getattr(self._client, "status", "running")
        return "" if status == "running" else f"the Dask client is {status!r}: the scheduler is gone or unreachable"

    @property
    def workers(self) -> int:
        """Worker threads in the cluster now (for batch sizing); the configured count if none yet."""
        return sum(self._client.nthreads().values()) or self._default_workers

    @property
    def client(self) -> Client:
        return self._client

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        future.set_running_or_notify_cancel()
        task = self._client.submit(_on_checked_worker, fn, *args, pure=False, retries=TASK_RETRIES, **kwargs)
        with self._lock:
            self._pending[task.key] = (task, future)
        self._done.add(task)
        self._wake.set()
        return future

    def _drain(self) -> None:
        """Hand each finished task's result (or exception) to its future, once."""
        checked = time.monotonic()
        while not self._closed.is_set():
            batch = self._done.next_batch(block=False) if self._done.has_ready() else []
            for task, result in batch:
                self._resolve(task, result)
            if not batch:
                self._wake.wait(0.05)
                self._wake.clear()
            if time.monotonic() - checked >= WATCHDOG_S:
                checked = time.monotonic()
                self._reap()

    def _resolve(self, task: Any, result: Any) -> None:
        with self._lock:
            entry = self._pending.pop(task.key, None)
        if entry is None:  # resolved already (by the watchdog, or a duplicate report)
            return
        future = entry[1]
        if task.status == "finished":
            future.set_result(result)
        elif task.status == "error":
            future.set_exception(result[1] if isinstance(result, tuple) else result)  # (type, exc, tb)
        elif isinstance(result, BaseException):
            future.set_exception(result)
        else:
            future.set_exception(CancelledError(f"dask task {task.key} ended as {task.status!r}"))

    def _reap(self) -> None:
        """Resolve pending tasks that ended without ``as_completed`` reporting them."""
        with self._lock:
            ended = [task for task, _ in self._pending.values() if task.status in ("finished", "error", "cancelled", "lost")]
        for task in ended:
            try:
                result: Any = task.result(timeout=5) if task.status == "finished" else task.exception(timeout=5)
            except Exception as exc:  # noqa: BLE001 - whatever ended the task is what the runner reports
                result = exc
            if task.status == "error" and not isinstance(result, BaseException):
                result = CancelledError(f"dask task {task.key} failed")
            self._resolve(task, result)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._closed.set()
        self._wake.set()
        with self._lock:
            pending = [future for _, future in self._pending.values()]
            self._pending.clear()
        for future in pending:  # nobody waits for a result that will not come
            if not future.done():
                future.set_exception(CancelledError("the Dask executor was shut down"))
        client = getattr(self, "_client", None)
        done = getattr(self, "_done", None)
        if client is not None and cancel_futures and done is not None:
            try:  # before joining the drainer, which waits while tasks are in flight
                client.cancel(list(done.futures))
            except (OSError, RuntimeError, TimeoutError):
                pass
        drainer = getattr(self, "_drainer", None)
        if drainer is not None and drainer is not threading.current_thread():
            drainer.join(timeout=1)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
