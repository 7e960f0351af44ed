"""Generic output schemas: arrays with dtype and shape patterns, records of named fields.

The engine validates every stage output against its declared schema before it is stored.
Concrete motion schemas live in ``schemas/`` and are built from these parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Union

from .errors import SchemaError

Dim = Union[int, str, None]  # fixed size, a named symbolic size shared across fields, or any


@dataclass(frozen=True)
class Array:
    """An ndarray of one dtype; ``shape`` entries are ints, symbol names, or None (any)."""

    dtype: str
    shape: tuple[Dim, ...]

    def check(self, value: Any, where: str, symbols: dict[str, int]) -> None:
        import numpy as np

        if not isinstance(value, np.ndarray):
            raise SchemaError(f"{where}: expected an ndarray, got {type(value).__name__}")
        if value.dtype != np.dtype(self.dtype):
            raise SchemaError(f"{where}: expected dtype {self.dtype}, got {value.dtype}")
        if value.ndim != len(self.shape):
            raise SchemaError(f"{where}: expected {len(self.shape)} dims {self._pattern()}, got shape {value.shape}")
        for axis, (want, got) in enumerate(zip(self.shape, value.shape)):
            if isinstance(want, int) and want != got:
                raise SchemaError(f"{where}: axis {axis} must be {want} {self._pattern()}, got shape {value.shape}")
            if isinstance(want, str):
                bound = symbols.setdefault(want, got)
                if bound != got:
                    raise SchemaError(f"{where}: axis {axis} ({want}) is {got} but {want}={bound} elsewhere")

    def _pattern(self) -> str:
        return "(" + ", ".join("?" if d is None else str(d) for d in self.shape) + ")"


@dataclass(frozen=True)
class Json:
    """A JSON-compatible value (dict, list, str, number, bool, None); no arrays inside."""

    def check(self, value: Any, where: str, symbols: dict[str, int]) -> None:
        _check_json(value, where)


def _check_json(value: Any, where: str) -> None:
    if value is None or isinstance(value, (bool, int, float, str)):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_json(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, item in value.items():
            if not isinstance(k, str):
                raise SchemaError(f"{where}: key {k!r} is not a string")
            _check_json(item, f"{where}.{k}")
        return
    raise SchemaError(f"{where}: {type(value).__name__} is not JSON-compatible")


@dataclass(frozen=True)
class Schema:
    """A named, versioned output schema: one array, one JSON value, or a record of fields.

    ``fields`` maps a field name to an ``Array`` or ``Json``; ``optional`` names fields that
    may be absent. With ``body`` set instead, the output is that single array/JSON value.
    """

    name: str
    version: str
    body: Array | Json | None = None
    fields: Mapping[str, Array | Json] = field(default_factory=dict)
    optional: frozenset[str] = frozenset()

    def validate(self, value: Any) -> None:
        """Raise ``SchemaError`` naming the offending field when ``value`` does not match."""
        symbols: dict[str, int] = {}
        if self.body is not None:
            self.body.check(value, self.name, symbols)
            return
        if not isinstance(value, dict):
            raise SchemaError(f"{self.name}: expected a record (dict), got {type(value).__name__}")
        for fname, spec in self.fields.items():
            if fname not in value:
                if fname in self.optional:
                    continue
                raise SchemaError(f"{self.name}.{fname}: required field is missing")
            spec.check(value[fname], f"{self.name}.{fname}", symbols)
        extra = sorted(set(value) - set(self.fields))
        if extra:
            raise SchemaError(f"{self.name}: unexpected field(s) {', '.join(extra)}")


ANY_JSON = Schema(name="json", version="1", body=Json())
