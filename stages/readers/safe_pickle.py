"""Restricted loading of the pickles and ``.npy``/``.npz`` files that dataset releases ship.

``pickle.load`` runs whatever callable a file names, so a downloaded ``.pkl`` is code. This module
lets a pickle rebuild only numpy arrays (plus the dtype and scalar objects numpy needs for them)
and plain containers and builtins. Any other global the stream asks for is refused with
``UnsafePickleError``, *before* it is looked up, imported or called, and the error names the file
and the refused ``module.name``.

Allowed globals (see ``_ALLOWED``):

* builtins: ``dict list tuple set frozenset str int float complex bool bytes bytearray``;
  ``collections.OrderedDict``;
* numpy: ``ndarray``, ``dtype``, ``_core.multiarray._reconstruct``, ``_core.multiarray.scalar``
  and ``_core.numeric._frombuffer`` (protocol-5 arrays); the numpy 1.x spelling ``numpy.core``
  maps to the same objects;
* ``_codecs.encode``, which protocol-2 pickles use to carry bytes, wrapped so that it only does
  the ``latin1`` str -> bytes step those pickles need.

Python 2 module names (``__builtin__``, ``copy_reg``) are mapped to their Python 3 names first.
Persistent ids are refused. Arrays of dtype ``object`` are allowed because their elements are
unpickled by the same restricted unpickler.

``load_array`` is the only way readers open ``.npy``/``.npz`` files: always with
``allow_pickle=False``, so an object array in one is refused rather than unpickled.
"""

from __future__ import annotations

import builtins
import collections
import io
import os
import pickle
from typing import Any

import numpy as np

from stages.readers.errors import ReaderError


class UnsafePickleError(ReaderError, pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list (or a persistent id); nothing ran."""

    def __init__(self, path: str, global_name: str, detail: str = ""):
        self.path = str(path)
        self.global_name = global_name
        why = detail or "only numpy arrays and plain containers/builtins may be unpickled"
        super().__init__(f"{self.path}: refused to unpickle global {global_name!r} ({why})")


def _latin1_encode(obj: Any, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """``_codecs.encode`` restricted to what protocol-2 pickles use it for: str -> latin1 bytes."""
    if not isinstance(obj, str) or encoding.lower().replace("_", "-") not in ("latin1", "latin-1"):
        raise pickle.UnpicklingError(f"_codecs.encode only allowed for str -> latin1, got "
                                     f"{type(obj).__name__} with encoding {encoding!r}")
    return obj.encode("latin1", errors)


def _numpy_core_objects() -> dict[str, Any]:
    # numpy >= 2 keeps these in numpy._core; numpy 1.x pickles name numpy.core (a shim in 2.x).
    from numpy._core import multiarray, numeric

    return {"multiarray._reconstruct": multiarray._reconstruct,
            "multiarray.scalar": multiarray.scalar,
            "numeric._frombuffer": numeric._frombuffer}


def _allowed_table() -> dict[tuple[str, str], Any]:
    table: dict[tuple[str, str], Any] = {}
    for name in ("dict", "list", "tuple", "set", "frozenset", "str", "int", "float", "complex", "bool",
                 "bytes", "bytearray"):
        table[("builtins", name)] = getattr(builtins, name)
    table[("collections", "OrderedDict")] = collections.OrderedDict
    table[("numpy", "ndarray")] = np.ndarray
    table[("numpy", "dtype")] = np.dtype
    for qual, obj in _numpy_core_objects().items():
        mod, name = qual.split(".")
        for prefix in ("numpy._core", "numpy.core"):
            table[(f"{prefix}.{mod}", name)] = obj
    table[("_codecs", "encode")] = _latin1_encode
    return table


_ALLOWED: dict[tuple[str, str], Any] = _allowed_table()
# Python 2 spellings that pickle's own fix_imports would translate.
_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


def allowed_globals() -> list[str]:
    """The ``module.name`` strings a pickle may reference (for docs and error messages)."""
    return sorted(f"{m}.{n}" for m, n in _ALLOWED)


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` whose ``find_class`` only resolves the allow-list (no imports)."""

    def __init__(self, file: Any, path: str = "<pickle>"):
        # latin1 lets Python 2 numpy pickles (str-typed array buffers) load; Python 3 pickles
        # are unaffected.
        super().__init__(file, encoding="latin1")
        self.path = str(path)

    def find_class(self, module: str, name: str) -> Any:
        key = (_PY2_MODULES.get(module, module), name)
        try:
            return _ALLOWED[key]
        except KeyError:
            raise UnsafePickleError(self.path, f"{module}.{name}") from None

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(self.path, f"persistent id {pid!r}", "persistent ids are not supported")


def loads_pickle(data: bytes, path: str = "<bytes>") -> Any:
    """Restricted-unpickle ``data``; ``path`` only names the source in error messages."""
    return _load(io.BytesIO(data), path)


def load_pickle(path: str | os.PathLike) -> Any:
    """Restricted-unpickle the file at ``path``.

    Raises ``UnsafePickleError`` for a refused global, ``ReaderError`` (naming the file) when
    the file is missing, truncated or not a pickle."""
    path = os.fspath(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise ReaderError(f"{path}: cannot open pickle: {exc.strerror or exc}") from None
    with f:
        return _load(f, path)


def _load(f: Any, path: str) -> Any:
    try:
        return RestrictedUnpickler(f, path).load()
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError,
            MemoryError, OverflowError, UnicodeDecodeError) as exc:
        raise ReaderError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None


def load_array(path: str | os.PathLike) -> np.ndarray | dict[str, np.ndarray]:
    """Load a ``.npy`` (returns the array) or ``.npz`` (returns a dict of arrays), never
    unpickling: object arrays are refused with a ``ReaderError`` naming the file."""
    path = os.fspath(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                return {key: loaded[key] for key in loaded.files}
        if not isinstance(loaded, np.ndarray):
            raise ReaderError(f"{path}: expected a .npy array or .npz archive, got {type(loaded).__name__}")
        return loaded
    except ReaderError:
        raise
    except OSError as exc:
        raise ReaderError(f"{path}: cannot read array file: {exc}") from None
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise ReaderError(f"{path}: holds a pickled object array; refused (arrays are loaded with "
                              f"allow_pickle=False)") from None
        raise ReaderError(f"{path}: not a readable .npy/.npz file ({exc})") from None
    except Exception as exc:  # zipfile.BadZipFile, EOFError, ...: name the file, keep one line
        raise ReaderError(f"{path}: not a readable .npy/.npz file ({type(exc).__name__}: {exc})") from None


__all__: list[str] = ["UnsafePickleError", "RestrictedUnpickler", "load_pickle", "loads_pickle", "load_array",
                      "allowed_globals"]
