"""Fault injection for crash tests: ``MOTIONPIPE_FAULT=<point>[:<n>]`` SIGKILLs the process
the n-th time (default first) execution passes ``point``. Inert when the variable is unset."""

from __future__ import annotations

import os
import signal

_counts: dict[str, int] = {}


def checkpoint(point: str) -> None:
    spec = os.environ.get("MOTIONPIPE_FAULT")
    if not spec:
        return
    name, _, nth = spec.partition(":")
    if name != point:
        return
    _counts[point] = _counts.get(point, 0) + 1
    if _counts[point] >= int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)
