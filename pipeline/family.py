"""Stage families: one stage function declared once, instantiated under several names in DAGs.

A family is declared statically, beside its function (its params, its schema, its granularity):

    @family(version="1", params=ShardParams, output=SHARD, granularity="group", group_by=shard_groups)
    def view_shards(samples, params, group_id, *, view):
        ...

and a DAG makes named instances of it, each with its inputs and its *bindings* (the function's
keyword-only parameters, fixed per instance):

    hml263_shards = view_shards.instance("hml263_shards", inputs={"samples": "hml263_samples"}, view=HML263)

An instance is an ordinary :class:`~pipeline.stage.Stage`. ``inputs``, ``output`` and ``version`` of
a family may be functions of the bindings (a view's ports and sample schema follow the view). A
function that takes ``**ports`` accepts the ports an instance names.

Workers find an instance through the engine: it is pickled as (family, name, inputs, bindings) and
rebuilt from its family, never looked up as a module attribute. Its code digest covers the family
function's module and the modules of the project functions its bindings hold (also inside a
dataclass binding, one level deep, e.g. a view's ``build``), not the DAG module that instantiates it;
its static key also covers the bindings' values.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import sys
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from .errors import DagError
from .schema import Schema
from .stage import RESERVED, Input, Stage, stage

Computed = Callable[..., Any]  # a function of the bindings (keyword arguments)


@dataclass(frozen=True)
class Family:
    """A declared family (see the module docstring). ``instance`` makes a named stage of it."""

    func: Callable[..., Any]
    version: str | Computed
    output: Schema | Computed
    inputs: Mapping[str, Input | str] | Computed | None = None
    params: type | None = None
    granularity: str = "clip"
    expand: bool = False
    group_by: Callable[..., Mapping[str, list[str]]] | None = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.func(*args, **kwargs)

    @property
    def name(self) -> str:
        return f"{self.func.__module__}:{self.func.__qualname__}"

    def bindings(self) -> dict[str, bool]:
        """The function's keyword-only parameters (the bindings): name -> whether it is required."""
        return {p.name: p.default is inspect.Parameter.empty
                for p in inspect.signature(self.func).parameters.values()
                if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in RESERVED}

    def instance(self, name: str, *, inputs: Mapping[str, Input | str] | None = None, params: type | None = None,
                 **bound: Any) -> Stage:
        """The stage ``name``: this family's function with ``bound`` fixed, reading ``inputs`` (the
        family's own, or computed from the bindings, when left out). ``params`` replaces the
        family's params class for this instance (e.g. a body-model choice with other defaults)."""
        where = f"stage {name!r} (family {self.name})"
        wanted = self.bindings()
        unknown = sorted(set(bound) - set(wanted))
        if unknown:
            raise DagError(f"{where}: {', '.join(unknown)} is not a keyword-only parameter of the family's function")
        missing = sorted(b for b, required in wanted.items() if required and b not in bound)
        if missing:
            raise DagError(f"{where}: binding(s) {', '.join(missing)} missing")
        ports = inputs if inputs is not None else _computed(self.inputs, bound)
        if ports is None:
            raise DagError(f"{where}: the family declares no inputs; give inputs=")
        declared = stage(name=name, version=_computed(self.version, bound), inputs=ports,
                         output=_computed(self.output, bound), params=params or self.params,
                         granularity=self.granularity, expand=self.expand, group_by=self.group_by)(self.func)
        return dataclasses.replace(declared, bound=dict(bound), family=self)


def family(*, version: str | Computed, output: Schema | Computed,
           inputs: Mapping[str, Input | str] | Computed | None = None, params: type | None = None,
           granularity: str = "clip", expand: bool = False,
           group_by: Callable[..., Mapping[str, list[str]]] | None = None) -> Callable[[Callable[..., Any]], Family]:
    """Declare a family (see the module docstring); the arguments are :func:`pipeline.stage`'s,
    where ``version``, ``output`` and ``inputs`` may be functions of the bindings."""

    def wrap(func: Callable[..., Any]) -> Family:
        return Family(func=func, version=version, output=output, inputs=inputs, params=params,
                      granularity=granularity, expand=expand, group_by=group_by)

    return wrap


def _computed(value: Any, bound: Mapping[str, Any]) -> Any:
    return value(**bound) if callable(value) and not isinstance(value, (Schema, type)) else value


def code_modules(func: Callable[..., Any], bound: Mapping[str, Any]) -> tuple[str, ...]:
    """The project modules an instance runs code from: the function's own and those of the
    functions its bindings hold (also as fields of a dataclass binding, one level deep) that live
    under the same code root (not installed libraries); sorted."""
    from .codedigest import code_root

    found = {func.__module__}
    for value in bound.values():
        members = [getattr(value, f.name) for f in dataclasses.fields(value)] \
            if dataclasses.is_dataclass(value) and not isinstance(value, type) else [value]
        found.update(m.__module__ for m in members if callable(m) and isinstance(getattr(m, "__module__", None), str))

    def root(module: str) -> str | None:
        file = getattr(sys.modules.get(module), "__file__", None)
        return code_root(module, file) if file else None

    own = root(func.__module__)
    return tuple(sorted(m for m in found if root(m) == own))


def canonical_bindings(bound: Mapping[str, Any]) -> Any:
    """The bindings as plain JSON for the static key: dataclasses by field, functions and classes
    by module and name, sets sorted."""
    return {name: _canonical(value) for name, value in sorted(bound.items())}


def _canonical(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"type": _callable_name(type(value)),
                "fields": {f.name: _canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (set, frozenset)):
        return sorted((_canonical(v) for v in value), key=lambda v: json.dumps(v, sort_keys=True))
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    if callable(value):
        return _callable_name(value)
    return repr(value)


def _callable_name(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}:{getattr(obj, '__qualname__', type(obj).__qualname__)}"
