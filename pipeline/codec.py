"""Deterministic byte encodings of stage outputs.

* ``npy``:  one ndarray, ``np.save`` format (fixed header, no pickle).
* ``json``: a JSON-compatible value, canonical JSON.
* ``npz``:  a record (dict) mixing arrays and JSON values: an uncompressed zip whose members
  are sorted, with fixed timestamps; non-array fields go to one ``__json__`` member.

Decoding sniffs the magic bytes, so a worker needs nothing but the blob.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

from .digest import canonical_json

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"
JSON_MEMBER = "__json__"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def _npy_bytes(array: Any) -> bytes:
    import numpy as np

    if array.dtype.hasobject:
        raise TypeError("object arrays cannot be stored (they would need pickle)")
    buf = io.BytesIO()
    # np.require keeps 0-d arrays 0-d (np.ascontiguousarray would make them 1-d)
    np.save(buf, np.require(array, requirements="C"), allow_pickle=False)
    return buf.getvalue()


def encode(value: Any) -> tuple[bytes, str]:
    """Return ``(bytes, codec)`` for a stage output."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return _npy_bytes(value), "npy"
    if isinstance(value, dict) and any(isinstance(v, np.ndarray) for v in value.values()):
        arrays = {k: v for k, v in value.items() if isinstance(v, np.ndarray)}
        rest = {k: v for k, v in value.items() if not isinstance(v, np.ndarray)}
        if JSON_MEMBER in arrays:
            raise ValueError(f"field name {JSON_MEMBER!r} is reserved")
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
            for name in sorted(arrays):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
                info.external_attr = 0o644 << 16
                zf.writestr(info, _npy_bytes(arrays[name]))
            info = zipfile.ZipInfo(f"{JSON_MEMBER}.json", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            zf.writestr(info, canonical_json(rest).encode("utf-8"))
        return buf.getvalue(), "npz"
    return canonical_json(value).encode("utf-8"), "json"


def decode(data: bytes) -> Any:
    """Inverse of ``encode``."""
    import numpy as np

    if data.startswith(NPY_MAGIC):
        return np.load(io.BytesIO(data), allow_pickle=False)
    if data.startswith(ZIP_MAGIC):
        out: dict[str, Any] = {}
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for name in zf.namelist():
                raw = zf.read(name)
                if name == f"{JSON_MEMBER}.json":
                    out.update(json.loads(raw))
                else:
                    out[name[: -len(".npy")]] = np.load(io.BytesIO(raw), allow_pickle=False)
        return out
    return json.loads(data)
