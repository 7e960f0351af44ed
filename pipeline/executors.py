"""Executors behind the ``concurrent.futures.Executor`` interface.

* ``serial``:  runs each batch in the calling process when it is submitted (debugging, tests).
* ``process``: ``ProcessPoolExecutor`` with the spawn start method and one BLAS/torch thread
  per worker (the default).
* ``dask``:    one Dask task per batch, on a ``LocalCluster`` or the cluster at ``executor.address``
  (``dask_executor.py``; needs the ``dask`` extra).
"""

from __future__ import annotations

import os
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any, Callable

from .errors import ConfigError


class SerialExecutor(Executor):
    """Runs work synchronously at ``submit`` time; results come back as done futures."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future


def make_executor(kind: str, workers: int, *, address: str = "", processes: bool = True,
                  python_path: list[str] | tuple[str, ...] = (),
                  env_libraries: list[str] | tuple[str, ...] = ()) -> Executor:
    """Build the executor named in config or on the command line (the keywords are Dask's)."""
    if kind == "serial":
        return SerialExecutor()
    if kind == "process":
        import multiprocessing

        from .worker import init_worker

        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=init_worker, initargs=(os.getpid(),))
    if kind == "dask":
        try:
            from .dask_executor import DaskExecutor
        except ImportError as exc:
            raise ConfigError(f"executor 'dask' needs dask[distributed] (pip install '.[dask]'): {exc}") from None
        return DaskExecutor(workers, address=address, processes=processes, python_path=python_path,
                            env_libraries=env_libraries)
    raise ConfigError(f"unknown executor {kind!r} (choose serial, process or dask)")
