"""Stages built by factories for a DAG module (one stage function, several named stages).

Workers import a stage by reference (module + attribute), so a stage that a factory builds for a
DAG must live at an attribute of the DAG module: :func:`declare` names it so, :func:`bind` puts it
there.
"""

from __future__ import annotations

import functools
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
    return stage(name=name, **kwargs)(call)


def bind(namespace: dict[str, Any], stages: list) -> list:
    """Put each declared stage in the DAG module's namespace under its name; returns ``stages``."""
    for st in stages:
        namespace[st.name] = st
    return stages
