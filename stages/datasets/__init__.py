"""Datasets: one module each, declaring in one place everything the project knows about a source.

A dataset module (``stages/datasets/<name>.py``) defines its canonical stages (thin wrappers over its
reader in ``stages/readers``) and one :class:`Dataset` named ``DATASET``:

* ``sources``: the raw file patterns and clip-id rules, as the DAGs' :class:`~pipeline.Source` list;
* ``stages``: the stages that turn those files into canonical records (``record`` schema);
* ``readers``: what ``motionpipe convert`` / ``inspect`` read one file with (``--source NAME``) and
  how they recognise such a file by its name;
* ``synth``: its synthetic writer (``motionpipe synth``) and release-shaped writer (``--scale``);
* ``example_paths``: where the example workspace keeps each source (the ``synth --clips`` layout);
* ``docs``: its section of the documentation.

DAGs list datasets (``stages.datasets.catalogue.sources_of`` / ``stages_of``), never patterns;
the catalogue also finds every dataset for the commands. Adding a dataset is one module here and
one line in a DAG (docs/datasets.md, "Adding a dataset").

This module is part of the code digest of every dataset's stages: it holds declarations only.
Synthetic writers are named by ``"module:function"`` strings, not imported, so that a writer's code
is not part of the digest either (editing a writer reruns no real clip).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from pipeline import Schema, Source, Stage
from schemas.clip import CLIP_SCHEMA


RELEASE = "release"  # the one clip id of single-file releases (their files join on it)


def release_id(rel_path: str) -> str:
    """Clip id of every file of a one-release source (a pickle plus its index files)."""
    return RELEASE


class IndexChoiceError(ValueError):
    """A file holds several clips and ``--index`` is missing or out of range (the message says which)."""


def read_entry(clips: Any, path: Path, index: int | None) -> Any:
    """Clip ``index`` of a multi-clip file given to convert/inspect (``clips``: its reader, with
    ``len`` and ``read(i)``), ``IndexChoiceError`` when ``--index`` is missing or out of range."""
    count = len(clips)
    if index is None:
        raise IndexChoiceError(f"{path}: holds {count} clips; pass --index N (0..{count - 1})")
    if not 0 <= index < count:
        raise IndexChoiceError(f"{path}: --index {index} is out of range (0..{count - 1})")
    return clips.read(index)


@dataclass(frozen=True)
class Reader:
    """One ``--source NAME`` of ``convert`` / ``inspect``: ``read(path, index, **options)`` returns a
    ClipRecord; ``guess(path)`` says whether a file name looks like one (``catch_all`` readers are
    tried after every specific one); ``options`` are the extra command-line options it takes."""

    name: str
    read: Callable[..., Any]
    guess: Callable[[Path], bool] | None = None
    catch_all: bool = False
    options: tuple[str, ...] = ()


@dataclass(frozen=True)
class Synth:
    """A dataset's synthetic writers, as ``"module:function"``.

    ``write(out, n_clips, seed, *, quirks, written)`` writes the ``synth --clips`` set (``written``:
    what the writers before it returned, for ``needs``); its seed is ``seed * 1000 + seed_slot``,
    a slot fixed forever so that adding a dataset changes no other set's bytes. ``extra``: written
    only when asked for. ``release(out, scale, seed, **options)`` writes the ``synth --scale`` set;
    ``release_by`` names the dataset whose release writer also writes this one (BABEL and the
    HumanML3D index annotate the AMASS files of one writer)."""

    write: str
    seed_slot: int
    needs: tuple[str, ...] = ()
    extra: bool = False
    release: str | None = None
    release_by: str | None = None


@dataclass(frozen=True)
class Dataset:
    """Everything one dataset declares (see the module docstring)."""

    name: str
    title: str
    sources: tuple[Source, ...]
    stages: tuple[Stage, ...] = ()
    readers: tuple[Reader, ...] = ()
    synth: Synth | None = None
    example_paths: Mapping[str, str] = field(default_factory=dict)
    docs: tuple[str, str] = ("", "")  # (file, heading): its section of the documentation
    record: Schema = CLIP_SCHEMA

    def source(self, name: str) -> Source:
        return next(s for s in self.sources if s.name == name)


def resolve(ref: str) -> Callable[..., Any]:
    """``"module:function"`` (a synthetic writer) -> the function."""
    import importlib

    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)
