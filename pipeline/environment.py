"""Environment digest: the interpreter and library versions that can change a stage's bytes.

Versions are read from installed distribution metadata (nothing is imported), so computing
the digest is cheap and ``motionpipe --help`` stays fast.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata

from .digest import digest_json

KEY_LIBRARIES = (
    "numpy", "scipy", "torch", "kornia", "jax", "jaxlib", "jaxopt",
    "opencv-contrib-python-headless", "OpenImageIO", "smplx", "pillow", "matplotlib",
)


def environment(extra_libraries: tuple[str, ...] | list[str] = ()) -> dict[str, object]:
    """The JSON description that enters every cache key."""
    libs: dict[str, str | None] = {}
    for name in sorted({*KEY_LIBRARIES, *extra_libraries}, key=str.lower):
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            libs[name] = None
    return {
        "python": f"{sys.implementation.name}-{sys.version_info.major}.{sys.version_info.minor}",
        "machine": platform.machine(),
        "libraries": libs,
    }


def environment_digest(env: dict[str, object]) -> str:
    return digest_json(env)
