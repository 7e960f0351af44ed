"""Stages built by factories for a DAG module (one stage function, several named stages).

Workers import a stage by reference (module + attribute), so a stage that a factory builds for a
DAG must live at an attribute of the DAG module: :func:`declare` names it so, :func:`bind` puts it
there. Its code digest, though, covers the code it runs (the function's module and the modules of
the callables its closure captures, e.g. a view's ``build``), not the DAG module: adding an
evaluation stage to a training DAG's file must not retrain the model.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from typing import Any, Callable

from pipeline import stage


def declare(module: str, func: Callable[..., Any], name: str, **kwargs: Any):
    """``stage(name=name, ...)(func)`` under ``module.<name>``: workers import stages by reference,
    so a stage built here for a DAG module is bound to that module's attribute ``name`` (the DAG
    module must assign it there: :func:`bind`)."""
    @functools.wraps(func)
    def call(*args: Any, **kw: Any) -> Any:
        return func(*args, **kw)

    call.__module__, call.__qualname__, call.__name__ = module, name, name
    return stage(name=name, code_modules=code_modules(func), **kwargs)(call)


def code_modules(func: Callable[..., Any]) -> tuple[str, ...]:
    """The project modules ``func`` runs code from: its own, and those of the functions (also
    inside dataclass instances, one level deep) its closure captures that live under the same code
    root (not installed libraries); sorted."""
    from pipeline.codedigest import code_root

    found = {func.__module__}
    for cell in func.__closure__ or ():
        try:
            value = cell.cell_contents
        except ValueError:  # an empty cell
            continue
        members = [getattr(value, f.name) for f in dataclasses.fields(value)] \
            if dataclasses.is_dataclass(value) and not isinstance(value, type) else [value]
        found.update(m.__module__ for m in members if callable(m) and isinstance(getattr(m, "__module__", None), str))

    def root(name: str):
        file = getattr(sys.modules.get(name), "__file__", None)
        return code_root(name, file) if file else None

    own = root(func.__module__)
    return tuple(sorted(m for m in found if root(m) == own))


def bind(namespace: dict[str, Any], stages: list) -> list:
    """Put each declared stage in the DAG module's namespace under its name; returns ``stages``."""
    for st in stages:
        namespace[st.name] = st
    return stages
