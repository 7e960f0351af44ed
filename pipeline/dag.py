"""DAGs: named sets of sources and stages, wired by name, checked once at load.

    dag = Dag("demo", sources=[Source("raw", pattern="*.npy")], stages=[center, velocity, stats])

Stage inputs name a source or another stage of the same DAG. ``load_dag`` imports
``dags.<name>`` (or ``module:attribute``) and returns its ``dag``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable, Iterable

from .errors import ConfigError, DagError
from .stage import Stage


def default_clip_id(rel_path: str) -> str:
    """Clip id of a source file: its relative POSIX path without the last suffix
    (``a/b.tar.gz`` -> ``a/b.tar``; ``.hidden`` and ``name.`` keep their dot)."""
    head, _, name = rel_path.rpartition("/")
    dot = name.rfind(".")
    if 0 < dot < len(name) - 1:
        name = name[:dot]
    return f"{head}/{name}" if head else name


@dataclass(frozen=True)
class Source:
    """Raw files under ``[sources.<name>] path``: one clip per file matching ``pattern``.

    ``pattern`` is an fnmatch pattern on the path relative to the source root ("*" crosses
    folders; ``{a,b}`` alternatives, e.g. ``"{train,val}.json"``). ``clip_id`` maps that relative
    path to the clip id.

    An ``optional`` source may be left out of ``pipeline.toml``. Its stages then have nothing to
    do: they do not run, and neither do the stages that need their outputs; ``run``, ``plan`` and
    ``status`` say "nothing to do (source <name> not configured)". A ``supplementary`` source
    (files that refine others, e.g. body models a user may bring, split lists, a label index) is
    different: left out, it is an empty set of files that its stages still run on.
    """

    name: str
    pattern: str = "*"
    clip_id: Callable[[str], str] = default_clip_id
    optional: bool = False
    supplementary: bool = False


class Dag:
    """A validated DAG; ``stages`` are kept in a deterministic topological order."""

    def __init__(self, name: str, sources: Iterable[Source], stages: Iterable[Stage], description: str = ""):
        self.name = name
        self.description = description
        self.sources = {s.name: s for s in sources}
        stage_list = list(stages)
        self.stage_map: dict[str, Stage] = {}
        for st in stage_list:
            if st.name in self.stage_map or st.name in self.sources:
                raise DagError(f"dag {name!r}: name {st.name!r} is used twice")
            self.stage_map[st.name] = st
        for st in stage_list:
            for port, inp in st.inputs.items():
                where = f"dag {name!r}: stage {st.name!r} input {port!r}"
                if inp.ref in self.sources:
                    if inp.broadcast:
                        raise DagError(f"{where}: a source cannot be broadcast")
                    continue
                upstream = self.stage_map.get(inp.ref)
                if upstream is None:
                    raise DagError(f"{where}: no source or stage named {inp.ref!r}")
                if inp.broadcast and upstream.granularity != "global":
                    raise DagError(f"{where}: broadcast needs a global stage, {inp.ref!r} is {upstream.granularity}")
                if not inp.broadcast and upstream.granularity == "global" and st.granularity != "global":
                    raise DagError(f"{where}: {inp.ref!r} is global; declare the port with broadcast=True")
        self.stages = self._toposort(stage_list)

    def _toposort(self, stage_list: list[Stage]) -> list[Stage]:
        order: list[Stage] = []
        state: dict[str, int] = {}

        def visit(st: Stage, path: list[str]) -> None:
            if state.get(st.name) == 2:
                return
            if state.get(st.name) == 1:
                raise DagError(f"dag {self.name!r}: cycle {' -> '.join(path + [st.name])}")
            state[st.name] = 1
            for inp in st.inputs.values():
                if inp.ref in self.stage_map:
                    visit(self.stage_map[inp.ref], path + [st.name])
            state[st.name] = 2
            order.append(st)

        for st in stage_list:
            visit(st, [])
        return order

    def upstream(self, names: Iterable[str]) -> list[Stage]:
        """The named stages and everything they depend on, in run order."""
        wanted: set[str] = set()
        todo = list(names)
        while todo:
            n = todo.pop()
            if n in wanted:
                continue
            if n not in self.stage_map:
                raise ConfigError(f"dag {self.name!r} has no stage {n!r} (stages: {', '.join(self.stage_map)})")
            wanted.add(n)
            todo.extend(i.ref for i in self.stage_map[n].inputs.values() if i.ref in self.stage_map)
        return [s for s in self.stages if s.name in wanted]

    def consumers(self, name: str) -> list[Stage]:
        return [s for s in self.stages if any(i.ref == name for i in s.inputs.values())]


def _module_and_attr(spec: str) -> tuple[str, str]:
    module_name, _, attr = spec.partition(":") if ":" in spec else (f"dags.{spec}", ":", "dag")
    return module_name, attr or "dag"


def known_stage_names(spec: str) -> set[str]:
    """Stage names of every DAG in the module of ``spec`` and in the ``dags`` package: a
    ``[params.<stage>]`` table naming none of them is a typo."""
    return {name for dag in known_dags(spec) for name in dag.stage_map}


def known_source_names(spec: str) -> set[str]:
    """Source names of the same DAGs: a ``[sources.<name>]`` table naming none of them is a typo."""
    return {name for dag in known_dags(spec) for name in dag.sources}


def known_dags(spec: str) -> list[Dag]:
    """Every DAG in the module of ``spec`` and in the modules of the ``dags`` package."""
    import pkgutil

    modules = {_module_and_attr(spec)[0]}
    try:
        package = importlib.import_module("dags")
        modules.update(f"dags.{m.name}" for m in pkgutil.iter_modules(package.__path__))
    except ModuleNotFoundError:
        pass
    found: list[Dag] = []
    for module_name in sorted(modules):
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        found.extend(value for value in vars(module).values() if isinstance(value, Dag))
    return found


def load_dag(spec: str) -> Dag:
    """Import a DAG: ``name`` means ``dags.<name>:dag``; ``module:attribute`` is taken as is."""
    module_name, attr = _module_and_attr(spec)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            raise ConfigError(f"DAG {spec!r}: module {module_name} not found") from None
        raise
    dag = getattr(module, attr or "dag", None)
    if not isinstance(dag, Dag):
        raise ConfigError(f"DAG {spec!r}: {module_name} has no Dag named {attr or 'dag'!r}")
    return dag
