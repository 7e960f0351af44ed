"""Stage declarations: a small pure function plus what the engine needs to run and cache it.

    @stage(name="center", version="1", inputs={"joints": Input("raw")},
           params=CenterParams, output=JOINTS)
    def center(joints, params):
        return joints - joints[:, :1]

Granularity:

* ``clip``   (default): called once per clip; inputs of several ports are joined by clip id
  (the first port's clips define the units; when every port is optional, the union does).
  With ``expand=True`` it returns ``{child_clip_id: value}`` (1 -> N, e.g. a clip and its mirror).
* ``global``: called once with every clip of each port, as a sorted lazy mapping (N -> 1).
* ``group``:  ``group_by(sorted_clip_ids, params)`` (or ``group_by(ids, params, sizes)``, with
  ``sizes`` the stored bytes of each clip's input) returns ``{group_id: [clip ids]}`` and the
  function is called once per group with that group's clips (N -> M, e.g. shards).

A port with ``broadcast=True`` feeds the single output of a global stage to every call.
Reserved parameter names the engine fills when the function asks for them: ``params``,
``clip_id`` (clip stages) and ``group_id`` (group stages).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from .errors import DagError
from .schema import Schema

GRANULARITIES = ("clip", "global", "group")
RESERVED = frozenset({"params", "clip_id", "group_id"})  # parameters the engine fills itself


class Notice(UserWarning):
    """Something a stage tells the user without failing (e.g. a file it skips on purpose)."""


def notice(message: str) -> None:
    """Report ``message`` from inside a stage: the run prints it as ``notice: <stage> <unit>: ...``."""
    import warnings

    warnings.warn(message, Notice, stacklevel=2)
GLOBAL_UNIT = "*"  # the unit id of a global stage's single action
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class Input:
    """A named input port: the output of stage (or source) ``ref``."""

    ref: str
    broadcast: bool = False  # the single output of a global stage, given to every call
    optional: bool = False  # join port that may lack some clips (value None then)


@dataclass(frozen=True)
class Stage:
    """A declared stage. Call it like the function it wraps."""

    name: str
    version: str
    func: Callable[..., Any]
    inputs: Mapping[str, Input]
    output: Schema
    params: type | None = None
    granularity: str = "clip"
    expand: bool = False
    group_by: Callable[..., Mapping[str, list[str]]] | None = None
    wants: frozenset[str] = field(default=frozenset())
    bound: Mapping[str, Any] = field(default_factory=dict)  # a family instance's bindings (pipeline.family)
    family: Any = None  # the pipeline.family.Family of an instance

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.func(*args, **self.bound, **kwargs)

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickled by reference: workers import the stage's module and look it up, or rebuild a
        # family instance from its family (load_instance, below).
        if self.family is not None:
            return (load_instance, (self.func.__module__, self.func.__qualname__, self.name, dict(self.inputs),
                                    self.params, dict(self.bound)))
        return (load_stage, (self.func.__module__, self.func.__qualname__))

    @property
    def module(self) -> str:
        return self.func.__module__

    @property
    def ref(self) -> str:
        own = f"{self.func.__module__}:{self.func.__qualname__}"
        return own if self.family is None else f"{own}[{self.name}]"

    def default_params(self) -> Any:
        return self.params() if self.params is not None else None

    def primary_port(self) -> str | None:
        """The port whose clips define the units of a clip stage (first non-broadcast port)."""
        for port, inp in self.inputs.items():
            if not inp.broadcast:
                return port
        return None

    def union_ports(self) -> list[str]:
        """The ports whose clips together define the units when every non-broadcast port of a
        clip stage is optional (a union: e.g. one set from two sources); else empty."""
        ports = [p for p, i in self.inputs.items() if not i.broadcast]
        if self.granularity == "clip" and len(ports) > 1 and all(self.inputs[p].optional for p in ports):
            return ports
        return []


def stage(*, name: str, version: str, inputs: Mapping[str, Input | str], output: Schema,
          params: type | None = None, granularity: str = "clip", expand: bool = False,
          group_by: Callable[..., Mapping[str, list[str]]] | None = None) -> Callable[[Callable[..., Any]], Stage]:
    """Declare a stage (see module docstring)."""

    def wrap(func: Callable[..., Any]) -> Stage:
        where = f"stage {name!r} ({func.__module__}.{func.__qualname__})"
        if not _NAME.match(name):
            raise DagError(f"{where}: name must match {_NAME.pattern}")
        if not isinstance(version, str) or not version:
            raise DagError(f"{where}: version must be a non-empty string")
        if granularity not in GRANULARITIES:
            raise DagError(f"{where}: granularity must be one of {', '.join(GRANULARITIES)}")
        if expand and granularity != "clip":
            raise DagError(f"{where}: expand=True needs granularity 'clip'")
        if (granularity == "group") != (group_by is not None):
            raise DagError(f"{where}: group_by is required for, and only for, granularity 'group'")
        if params is not None and not (isinstance(params, type) and dataclasses.is_dataclass(params)):
            raise DagError(f"{where}: params must be a dataclass class (not an instance)")
        ports = {p: (i if isinstance(i, Input) else Input(i)) for p, i in inputs.items()}
        if not ports:
            raise DagError(f"{where}: a stage needs at least one input")
        if granularity != "clip" and any(i.broadcast or i.optional for i in ports.values()):
            raise DagError(f"{where}: broadcast/optional ports are for clip stages")
        if granularity == "clip" and all(i.broadcast for i in ports.values()):
            raise DagError(f"{where}: a clip stage needs one non-broadcast input")
        signature = inspect.signature(func)
        wants = frozenset(signature.parameters) & RESERVED
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values())
        missing = [] if takes_any else [p for p in ports if p not in signature.parameters]
        if missing:
            raise DagError(f"{where}: function has no parameter for port(s) {', '.join(missing)}")
        if params is not None and "params" not in wants:
            raise DagError(f"{where}: declares params but the function takes no 'params' argument")
        return Stage(name=name, version=version, func=func, inputs=ports, output=output, params=params,
                     granularity=granularity, expand=expand, group_by=group_by, wants=wants)

    return wrap


def load_stage(module: str, qualname: str) -> Stage:
    """Import a stage by reference (how workers find it)."""
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not isinstance(obj, Stage):
        raise DagError(f"{module}:{qualname} is not a declared stage")
    return obj


def load_instance(module: str, qualname: str, name: str, inputs: Mapping[str, Input], params: type | None,
                  bound: Mapping[str, Any]) -> Stage:
    """Rebuild a family instance from its family (pipeline.family; how workers find it)."""
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not callable(getattr(obj, "instance", None)):
        raise DagError(f"{module}:{qualname} is not a declared stage family")
    return obj.instance(name, inputs=inputs, params=params, **bound)
