"""The catalogue of datasets: every module of ``stages.datasets`` and what DAGs and commands ask
of them (their sources and stages, the ``convert`` readers, the synthetic writers in seed order)."""

from __future__ import annotations

import functools
import importlib
import pkgutil
from pathlib import Path
from typing import Any, Iterable

import stages.datasets as package
from pipeline import Source, Stage
from stages.datasets import Dataset, Reader, resolve


def sources_of(datasets: Iterable[Dataset], only: Iterable[str] | None = None) -> list[Source]:
    """The sources of ``datasets`` in order (``only``: just those names), each once."""
    keep = set(only) if only is not None else None
    found: dict[str, Source] = {}
    for ds in datasets:
        for src in ds.sources:
            if keep is None or src.name in keep:
                found.setdefault(src.name, src)
    return list(found.values())


def stages_of(datasets: Iterable[Dataset]) -> list[Stage]:
    """The canonical stages of ``datasets`` in order, each once."""
    found: dict[str, Stage] = {}
    for ds in datasets:
        for st in ds.stages:
            found.setdefault(st.name, st)
    return list(found.values())


@functools.lru_cache(maxsize=1)
def registry() -> dict[str, Dataset]:
    """Every dataset of this package, by name (modules in name order); checks that names, source
    names, reader names and seed slots are unique. Found once per process (callers only read it)."""
    found: dict[str, Dataset] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        dataset = getattr(importlib.import_module(f"{package.__name__}.{info.name}"), "DATASET", None)
        if isinstance(dataset, Dataset):
            if dataset.name in found:
                raise ValueError(f"dataset {dataset.name!r} is declared twice ({info.name})")
            found[dataset.name] = dataset
    _check_unique(found.values())
    return found


def _check_unique(datasets: Iterable[Dataset]) -> None:
    seen: dict[str, dict[Any, str]] = {"source": {}, "reader": {}, "seed slot": {}}
    for ds in datasets:
        keys = [("source", s.name) for s in ds.sources] + [("reader", r.name) for r in ds.readers]
        if ds.synth is not None:
            keys.append(("seed slot", ds.synth.seed_slot))
        for kind, key in keys:
            other = seen[kind].setdefault(key, ds.name)
            if other != ds.name:
                raise ValueError(f"datasets {other!r} and {ds.name!r} both declare {kind} {key!r}")


def readers() -> dict[str, Reader]:
    """Every ``--source`` reader by name, in dataset order."""
    return {r.name: r for ds in registry().values() for r in ds.readers}


def guess_reader(path: Path) -> str | None:
    """The reader a file's name points to: the first specific match, else the first catch-all."""
    candidates = list(readers().values())
    for reader in sorted(candidates, key=lambda r: r.catch_all):
        if reader.guess is not None and reader.guess(path):
            return reader.name
    return None


def synth_order() -> list[Dataset]:
    """Datasets with a synthetic writer, by seed slot (the order ``synth`` writes them in)."""
    return sorted((ds for ds in registry().values() if ds.synth is not None), key=lambda ds: ds.synth.seed_slot)


# A synth name that was renamed, for one release (motionpipe synth --sources): old -> new.
DEPRECATED_SYNTH_NAMES = {"xpose": "expose"}


def synth_names(extra: bool = False) -> list[str]:
    """The datasets ``synth`` writes by default (or, with ``extra``, also those written on request)."""
    return [ds.name for ds in synth_order() if extra or not ds.synth.extra]


def synthesize(out: Path, names: list[str], n_clips: int, seed: int, quirks: bool = False) -> dict[str, Any]:
    """Write the ``synth --clips`` set of every dataset in ``names`` under ``out`` (plus the ones
    they annotate: ``Synth.needs``), in seed-slot order; returns what each writer returned."""
    order = synth_order()
    known = [ds.name for ds in order]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown source(s) {', '.join(unknown)} (choose from {', '.join(known)})")
    by_name = {ds.name: ds for ds in order}
    wanted = set(names)
    for name in names:
        wanted.update(by_name[name].synth.needs)
    written: dict[str, Any] = {}
    for ds in order:
        if ds.name in wanted:
            written[ds.name] = resolve(ds.synth.write)(out, n_clips, seed * 1000 + ds.synth.seed_slot,
                                                       quirks=quirks, written=written)
    return written


def example_paths(datasets: Iterable[Dataset]) -> dict[str, str]:
    """``[sources]`` paths of the example workspace (the ``synth --clips`` layout) of ``datasets``."""
    paths: dict[str, str] = {}
    for ds in datasets:
        paths.update(ds.example_paths)
    return paths
