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

Stand-ins (opt-in, for formats that pickle a few foreign classes as plain data, such as the
chumpy arrays of the official SMPL model files): ``stand_ins`` names globals (``"module.name"``,
or ``"module.*"`` for every name in a module and its sub-modules) that resolve to inert
:class:`StandIn` subclasses instead of being refused. A stand-in imports nothing and runs
nothing: it takes no constructor arguments and only records the state the stream passes to
BUILD, for the caller to turn into arrays. With stand-ins enabled, ``copyreg._reconstructor``
(how protocol 0/1 pickles build such objects) is accepted for stand-in classes only, and
``builtins.object`` (its base argument) resolves. Without ``stand_ins`` nothing changes.

``load_array`` is the only way readers open ``.npy``/``.npz`` files: always with
``allow_pickle=False``, so an object array in one is refused (``PickledArrayError``, naming the
file and, for an ``.npz``, the key) rather than unpickled. ``keys`` restricts an ``.npz`` read
to the members a caller uses; the others are never read.
"""

from __future__ import annotations

import builtins
import collections
import io
import os
import pickle
from collections.abc import Iterable
from typing import Any, ClassVar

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


class StandIn:
    """Inert record of an object a pickle built from a stand-in global (see the module notes).

    ``global_name`` is the ``module.name`` the stream named; ``state`` is what the stream passed
    to BUILD (None if nothing). Nothing of the named class is imported or run."""

    __slots__ = ("state",)
    global_name: ClassVar[str] = ""

    def __new__(cls, *args: Any, **kwargs: Any) -> "StandIn":
        if cls is StandIn or args or kwargs:
            raise pickle.UnpicklingError(f"stand-in {cls.global_name or 'StandIn'!r} takes no "
                                         "constructor arguments")
        obj = super().__new__(cls)
        obj.state = None
        return obj

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def __repr__(self) -> str:
        return f"<stand-in {self.global_name}>"


def _stand_in_reconstructor(cls: Any, base: Any, state: Any) -> StandIn:
    """``copyreg._reconstructor`` restricted to ``(stand-in class, object, None)``."""
    if not (isinstance(cls, type) and issubclass(cls, StandIn) and cls is not StandIn) \
            or base is not object or state is not None:
        raise pickle.UnpicklingError("copyreg._reconstructor is only allowed for stand-in classes")
    return cls.__new__(cls)


def _check_stand_ins(stand_ins: Iterable[str]) -> frozenset[str]:
    out = frozenset(stand_ins)
    for entry in out:
        module, _, name = entry.rpartition(".") if isinstance(entry, str) else ("", "", "")
        if not module or not name:
            raise ValueError(f"stand-in names must be 'module.name' or 'module.*', got {entry!r}")
    return out


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` whose ``find_class`` only resolves the allow-list (no imports), plus
    the ``stand_ins`` the caller names (inert :class:`StandIn` records)."""

    def __init__(self, file: Any, path: str = "<pickle>", stand_ins: Iterable[str] = ()):
        # latin1 lets Python 2 numpy pickles (str-typed array buffers) load; Python 3 pickles
        # are unaffected.
        super().__init__(file, encoding="latin1")
        self.path = str(path)
        self.stand_ins = _check_stand_ins(stand_ins)
        self._stand_in_modules = tuple(e[:-2] for e in self.stand_ins if e.endswith(".*"))
        self._stand_in_classes: dict[str, type[StandIn]] = {}  # per load: nothing global grows

    def _stand_in_class(self, global_name: str) -> type[StandIn]:
        cls = self._stand_in_classes.get(global_name)
        if cls is None:
            cls = type(global_name.rpartition(".")[2], (StandIn,), {"__slots__": (), "global_name": global_name})
            self._stand_in_classes[global_name] = cls
        return cls

    def _is_stand_in(self, module: str, name: str) -> bool:
        if f"{module}.{name}" in self.stand_ins:
            return True
        return any(module == m or module.startswith(m + ".") for m in self._stand_in_modules)

    def find_class(self, module: str, name: str) -> Any:
        key = (_PY2_MODULES.get(module, module), name)
        try:
            return _ALLOWED[key]
        except KeyError:
            pass
        if self.stand_ins:
            if self._is_stand_in(*key):
                return self._stand_in_class(f"{key[0]}.{key[1]}")
            if key == ("copyreg", "_reconstructor"):
                return _stand_in_reconstructor
            if key == ("builtins", "object"):
                return object
        raise UnsafePickleError(self.path, f"{module}.{name}")

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(self.path, f"persistent id {pid!r}", "persistent ids are not supported")


def loads_pickle(data: bytes, path: str = "<bytes>", stand_ins: Iterable[str] = ()) -> Any:
    """Restricted-unpickle ``data``; ``path`` only names the source in error messages."""
    return _load(io.BytesIO(data), path, stand_ins)


def load_pickle(path: str | os.PathLike, stand_ins: Iterable[str] = ()) -> Any:
    """Restricted-unpickle the file at ``path`` (``stand_ins``: see the module notes).

    Raises ``UnsafePickleError`` for a refused global, ``ReaderError`` (naming the file) when
    the file is missing, truncated or not a pickle."""
    path = os.fspath(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise ReaderError(f"{path}: cannot open pickle: {exc.strerror or exc}") from None
    with f:
        return _load(f, path, stand_ins)


def _load(f: Any, path: str, stand_ins: Iterable[str] = ()) -> Any:
    try:
        return RestrictedUnpickler(f, path, stand_ins).load()
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError,
            MemoryError, OverflowError, UnicodeDecodeError) as exc:
        raise ReaderError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None


class PickledArrayError(ReaderError):
    """An ``.npy``/``.npz`` member is a pickled object array; it was not unpickled."""

    def __init__(self, path: str, key: str | None = None):
        self.path, self.key = str(path), key
        where = f"key {key!r} " if key is not None else ""
        super().__init__(f"{self.path}: {where}holds a pickled object array; refused (arrays are loaded "
                         "with allow_pickle=False)")


def load_array(path: str | os.PathLike,
               keys: Iterable[str] | None = None) -> np.ndarray | dict[str, np.ndarray]:
    """Load a ``.npy`` (returns the array) or ``.npz`` (returns a dict of arrays), never
    unpickling: object arrays are refused with a ``PickledArrayError`` naming the file (and
    the key). ``keys``: read only these ``.npz`` members (those present); None reads all."""
    path = os.fspath(path)
    wanted = None if keys is None else list(dict.fromkeys(keys))
    key = None
    try:
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                names = loaded.files if wanted is None else [k for k in wanted if k in loaded.files]
                out = {}
                for key in names:
                    out[key] = loaded[key]
                return out
        if not isinstance(loaded, np.ndarray):
            raise ReaderError(f"{path}: expected a .npy array or .npz archive, got {type(loaded).__name__}")
        return loaded
    except ReaderError:
        raise
    except OSError as exc:
        raise ReaderError(f"{path}: cannot read array file: {exc}") from None
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise PickledArrayError(path, key) from None
        raise ReaderError(f"{path}: not a readable .npy/.npz file ({exc})") from None
    except Exception as exc:  # zipfile.BadZipFile, EOFError, ...: name the file, keep one line
        raise ReaderError(f"{path}: not a readable .npy/.npz file ({type(exc).__name__}: {exc})") from None


__all__: list[str] = ["UnsafePickleError", "PickledArrayError", "RestrictedUnpickler", "StandIn", "load_pickle",
                      "loads_pickle", "load_array", "allowed_globals"]
