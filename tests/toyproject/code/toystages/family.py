"""A stage family: one function, instantiated twice by the toy ``family`` DAG with other bindings."""

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pipeline import family
from toystages.helpers import scale_values
from toystages.parse import VECTOR


@dataclass(frozen=True)
class Rule:
    """A binding holding a function: its module is part of each instance's code digest."""

    weight: float
    apply: Callable = scale_values


@dataclass(frozen=True)
class ShiftParams:
    shift: float = 0.0


@family(version="1", params=ShiftParams, output=VECTOR)
def weighted(params, clip_id, *, rule: Rule, **ports):
    """The sum of the named ports, each scaled by the rule's weight, plus ``params.shift``."""
    total = sum(rule.apply(np.asarray(ports[p]), rule.weight) for p in sorted(ports))
    return total + params.shift
