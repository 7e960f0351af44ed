"""``pipeline.toml``: load, validate, resolve paths.

Every problem is a ``ConfigError`` whose message starts with the file and names the key,
e.g. ``pipeline.toml: executor.workers must be an integer, got str 'two'``. Relative paths
resolve against the folder of the toml file.

    [store]
    path = ".motionpipe"          # blob store, manifest and lock
    blobs = ""                    # blob store elsewhere: a path or fsspec URL (s3://..., memory://...)
    [executor]
    kind = "process"              # serial | process | dask
    workers = 2
    batch_size = 0                # clips per task; 0 = automatic
    address = ""                  # dask: scheduler address (tcp://host:8786); "" = a LocalCluster
    processes = true              # dask LocalCluster: worker processes (false: threads)
    [run]
    dag = "demo"                  # dags/<name>.py, or "module:attribute"
    keep_going = true
    [engine]
    python_path = []              # extra import roots for stage/DAG code (workers get them too)
    env_libraries = []            # more distributions whose versions enter every cache key
    [sources.<name>]
    path = "raw/<name>"           # or an fsspec URL (docs/scale-out.md)
    [params.<stage>]
    key = value
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ConfigError

CONFIG_NAME = "pipeline.toml"
EXECUTORS = ("serial", "process", "dask")

# section -> {key: (type, default)}; None as type means "free-form table"
_SCHEMA: dict[str, dict[str, tuple[type | tuple[type, ...], Any]]] = {
    "store": {"path": (str, ".motionpipe"), "blobs": (str, "")},
    "executor": {"kind": (str, "process"), "workers": (int, 0), "batch_size": (int, 0), "address": (str, ""),
                 "processes": (bool, True)},
    "run": {"dag": (str, ""), "keep_going": (bool, True)},
    "engine": {"python_path": (list, []), "env_libraries": (list, [])},
}
_TABLES = ("sources", "params")
_SOURCE_KEYS = {"path": str}


@dataclass
class Config:
    """A validated ``pipeline.toml``."""

    path: Path
    store: Path
    executor: str = "process"
    workers: int = 0  # 0 = number of CPUs
    batch_size: int = 0
    address: str = ""  # dask scheduler; "" = start a LocalCluster
    processes: bool = True  # dask LocalCluster workers are processes (False: threads)
    blobs: str = ""  # blob store path or URL; "" = the store folder
    dag: str = ""
    keep_going: bool = True
    python_path: list[Path] = field(default_factory=list)
    env_libraries: list[str] = field(default_factory=list)
    sources: dict[str, Path | str] = field(default_factory=dict)  # a folder, or an fsspec URL
    params: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def root(self) -> Path:
        return self.path.parent

    @property
    def blob_location(self) -> str:
        """Where blobs live: the store folder, or ``store.blobs`` (a path or fsspec URL)."""
        return self.blobs or str(self.store)

    def effective_workers(self) -> int:
        return self.workers if self.workers > 0 else max(1, os.cpu_count() or 1)


def _type_label(tp: type | tuple[type, ...]) -> str:
    names = {str: "a string", int: "an integer", bool: "true or false", list: "a list", dict: "a table"}
    return names.get(tp, str(tp)) if isinstance(tp, type) else " or ".join(names[t] for t in tp)


def _check_type(value: Any, tp: type, where: str) -> None:
    ok = isinstance(value, tp) and not (tp is int and isinstance(value, bool))
    if not ok:
        raise ConfigError(f"{where} must be {_type_label(tp)}, got {type(value).__name__} {value!r}")


def _location(root: Path, value: str, where: str, must_exist: bool = False) -> Path | str:
    """A path relative to the toml's folder, or an fsspec URL kept as is (``file://`` becomes a path).
    Remote URLs are checked when they are used (scan, first blob write), not here."""
    from .storage import is_url, local_path

    if is_url(value):
        path = local_path(value)
        if path is None:
            return value
        value = path
    resolved = (root / value).resolve()
    if must_exist and not resolved.exists():
        raise ConfigError(f"{where}: {resolved} does not exist")
    return resolved


def find_config(start: Path) -> Path:
    """The ``pipeline.toml`` in ``start`` or its nearest parent."""
    start = start.resolve()
    for folder in (start, *start.parents):
        candidate = folder / CONFIG_NAME
        if candidate.is_file():
            return candidate
    raise ConfigError(f"no {CONFIG_NAME} in {start} or any parent folder (create one with 'motionpipe init DIR')")


def load_config(path: Path) -> Config:
    """Read and validate a ``pipeline.toml``."""
    path = Path(path).resolve()
    name = path.name
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None

    known = sorted([*_SCHEMA, *_TABLES])
    for key in raw:
        if key not in known:
            raise ConfigError(f"{name}: unknown key '{key}' (known sections: {', '.join(known)})")
        if not isinstance(raw[key], dict):
            raise ConfigError(f"{name}: '{key}' must be a table ([{key}])")

    values: dict[str, Any] = {}
    for section, keys in _SCHEMA.items():
        table = raw.get(section, {})
        for key in table:
            if key not in keys:
                raise ConfigError(f"{name}: unknown key '{section}.{key}' (known: {', '.join(sorted(keys))})")
        for key, (tp, default) in keys.items():
            value = table.get(key, default)
            _check_type(value, tp, f"{name}: {section}.{key}")
            values[f"{section}.{key}"] = value

    root = path.parent
    if values["executor.kind"] not in EXECUTORS:
        raise ConfigError(f"{name}: executor.kind must be one of {', '.join(EXECUTORS)}, got {values['executor.kind']!r}")
    for key in ("executor.workers", "executor.batch_size"):
        if values[key] < 0:
            raise ConfigError(f"{name}: {key} must be >= 0, got {values[key]}")
    for key in ("engine.python_path", "engine.env_libraries"):
        for i, item in enumerate(values[key]):
            _check_type(item, str, f"{name}: {key}[{i}]")

    sources: dict[str, Path] = {}
    for src, table in raw.get("sources", {}).items():
        where = f"{name}: sources.{src}"
        if not isinstance(table, dict):
            raise ConfigError(f"{where} must be a table ([sources.{src}])")
        for key in table:
            if key not in _SOURCE_KEYS:
                raise ConfigError(f"{where}.{key}: unknown key (known: {', '.join(_SOURCE_KEYS)})")
        if "path" not in table:
            raise ConfigError(f"{where}.path is missing")
        _check_type(table["path"], str, f"{where}.path")
        sources[src] = _location(root, table["path"], f"{where}.path", must_exist=True)

    params: dict[str, dict[str, Any]] = {}
    for stage_name, table in raw.get("params", {}).items():
        if not isinstance(table, dict):
            raise ConfigError(f"{name}: params.{stage_name} must be a table ([params.{stage_name}])")
        params[stage_name] = table

    return Config(
        path=path,
        store=(root / values["store.path"]).resolve(),
        executor=values["executor.kind"],
        workers=values["executor.workers"],
        batch_size=values["executor.batch_size"],
        address=values["executor.address"],
        processes=values["executor.processes"],
        blobs=str(_location(root, values["store.blobs"], f"{name}: store.blobs")) if values["store.blobs"] else "",
        dag=values["run.dag"],
        keep_going=values["run.keep_going"],
        python_path=[(root / p).resolve() for p in values["engine.python_path"]],
        env_libraries=list(values["engine.env_libraries"]),
        sources=sources,
        params=params,
    )
