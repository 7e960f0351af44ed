"""Code digests: AST-normalised source of a module and its transitive in-repo imports.

A stage's code digest covers the stage's own module and every module it imports, directly or
not, that lives under the same code root (the folder holding its top-level package), except
the engine itself and packages of other installed distributions. Sources are parsed, docstrings dropped and the AST dumped without line
numbers, so comment, docstring and formatting edits leave the digest unchanged while any edit
to a helper changes it.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import json
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

from .digest import digest_json, sha256_text

ENGINE_PACKAGE = "pipeline"


@dataclass(frozen=True)
class CodeDigest:
    """Digest of a stage's code plus the per-file digests it was built from."""

    digest: str
    files: dict[str, str]  # path relative to the code root -> normalised-source digest


def _strip_docstrings(tree: ast.AST) -> None:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]


Imports = list[tuple[int, str | None, list[str]]]  # (level, module, names) of each import statement
_parse_cache: dict[tuple[str, int, int], tuple[str, Imports]] = {}
_session: dict[str, Any] | None = None  # see digest_session


def _parse(path: Path) -> tuple[str, Imports]:
    """Normalised digest of one file and its import statements (level, module, names).

    Memoised in the process by (path, mtime, size) and, inside :func:`digest_session` with a
    cache file, across processes: a file whose size and mtime are unchanged is not read, and one
    whose bytes hash as before (a ``touch``, a checkout) is not parsed again."""
    session = _session
    if session is not None and str(path) in session["seen"]:
        return session["seen"][str(path)]
    st = path.stat()
    cache_key = (str(path), st.st_mtime_ns, st.st_size)
    hit = _parse_cache.get(cache_key)
    stored = session["disk"].get(str(path)) if session is not None else None
    if hit is None and stored is not None and (stored["mtime_ns"], stored["size"]) == (st.st_mtime_ns, st.st_size):
        hit = _stored_result(stored)
    if hit is None:
        raw = path.read_bytes()
        raw_sha = hashlib.sha256(raw).hexdigest()
        hit = _stored_result(stored) if stored is not None and stored["sha256"] == raw_sha else _digest_source(raw, path)
        if session is not None:
            session["disk"][str(path)] = {"mtime_ns": st.st_mtime_ns, "size": st.st_size, "sha256": raw_sha,
                                          "digest": hit[0], "imports": hit[1]}
            session["dirty"] = True
    _parse_cache[cache_key] = hit
    if session is not None:
        session["seen"][str(path)] = hit
    return hit


def _stored_result(stored: dict[str, Any]) -> tuple[str, Imports]:
    """A cache-file entry as ``_parse`` returns it (JSON turned the import tuples into lists)."""
    return stored["digest"], [(level, module, list(names)) for level, module, names in stored["imports"]]


def _digest_source(raw: bytes, path: Path) -> tuple[str, Imports]:
    tree = ast.parse(raw, filename=str(path))
    _strip_docstrings(tree)
    digest = sha256_text(ast.dump(tree, annotate_fields=False, include_attributes=False))
    imports: Imports = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports.extend((0, alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            imports.append((node.level, node.module, [alias.name for alias in node.names]))
    return digest, imports


@contextlib.contextmanager
def digest_session(cache_file: Path | None = None) -> Iterator[None]:
    """Compute many code digests at once (every stage of a DAG): inside, each file is stat-ed and
    each import resolved once, and with ``cache_file`` (a JSON file the engine keeps in the
    store) parse results persist across invocations, keyed by path, size and mtime with a
    content check on a miss. Files are assumed not to change while the session lasts."""
    global _session
    if _session is not None:  # nested: the outer session does the work
        yield
        return
    disk: dict[str, Any] = {}
    if cache_file is not None:
        try:
            loaded = json.loads(cache_file.read_text())
            if loaded.get("version") == _CACHE_VERSION:
                disk = loaded["files"]
        except (OSError, ValueError, KeyError, AttributeError):
            disk = {}  # missing or unreadable: rebuilt below
    _session = {"disk": disk, "seen": {}, "resolved": {}, "deps": {}, "digests": {}, "dirty": False}
    try:
        yield
    finally:
        session, _session = _session, None
        if cache_file is not None and session["dirty"]:
            _write_cache(cache_file, session["disk"])


_CACHE_VERSION = 1


def _write_cache(cache_file: Path, files: dict[str, Any]) -> None:
    """Atomically (temp file + rename); a cache that cannot be written is only a slower next run."""
    tmp = cache_file.with_name(f"{cache_file.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps({"version": _CACHE_VERSION, "files": files}, sort_keys=True))
        os.replace(tmp, cache_file)
    except OSError:
        tmp.unlink(missing_ok=True)


def code_root(module_name: str, module_file: str) -> Path:
    """Folder that holds the top-level package of ``module_name``."""
    path = Path(module_file).resolve()
    depth = module_name.count(".") + (1 if path.name == "__init__.py" else 0)
    root = path.parent
    for _ in range(depth):
        root = root.parent
    return root


def _module_file(root: Path, dotted: str) -> Path | None:
    """The file of module ``dotted`` under ``root`` (``a/b.py`` or ``a/b/__init__.py``), or None.
    Looked up in folder listings read once per session, not by two stat calls per candidate."""
    *packages, leaf = dotted.split(".")
    folder = os.path.join(str(root), *packages)
    if f"{leaf}.py" in _files_in(folder):
        return Path(folder, f"{leaf}.py")
    package = os.path.join(folder, leaf)
    if "__init__.py" in _files_in(package):
        return Path(package, "__init__.py")
    return None


def _files_in(folder: str) -> frozenset[str]:
    """Names of the regular files in ``folder`` (empty when it is not one); memoised per session."""
    session = _session
    key = folder
    if session is not None and key in session["resolved"]:
        return session["resolved"][key]
    try:
        with os.scandir(folder) as entries:
            names = frozenset(e.name for e in entries if e.is_file())
    except OSError:  # missing, or not a folder
        names = frozenset()
    if session is not None:
        session["resolved"][key] = names
    return names


def _package_of(module_name: str, is_package: bool) -> str:
    return module_name if is_package else module_name.rpartition(".")[0]


@functools.lru_cache(maxsize=1)
def _distributions() -> dict[str, list[str]]:
    return metadata.packages_distributions()


def _other_distribution(top: str, own: str, root: Path) -> bool:
    """True when the code root is an installation folder (site-packages) and top-level package
    ``top`` belongs to another distribution than the stage's own: a stage installed without
    ``-e`` must not pull numpy into its digest. In a source tree everything under the root counts."""
    if root.name not in ("site-packages", "dist-packages"):
        return False
    dists = _distributions().get(top)
    return bool(dists) and set(dists) != set(_distributions().get(own) or [])


def code_digest(module_name: str, module_file: str, exclude: tuple[str, ...] = (ENGINE_PACKAGE,)) -> CodeDigest:
    """Digest of a module and its transitive in-repo imports (see module docstring); inside a
    :func:`digest_session`, computed once per module."""
    session = _session
    if session is None:
        return _code_digest(module_name, module_file, exclude)
    key = (module_name, module_file, exclude)
    found = session["digests"].get(key)
    if found is None:
        found = session["digests"][key] = _code_digest(module_name, module_file, exclude)
    return found


def _code_digest(module_name: str, module_file: str, exclude: tuple[str, ...]) -> CodeDigest:
    root = code_root(module_name, module_file)
    own = module_name.split(".")[0]
    files: dict[str, str] = {}
    queue: list[tuple[str, Path]] = [(module_name, Path(module_file).resolve())]
    seen: set[str] = set()
    while queue:
        name, path = queue.pop()
        if name in seen:
            continue
        seen.add(name)
        digest, deps = _direct_dependencies(name, path, root, own, exclude)
        files[path.relative_to(root).as_posix()] = digest
        queue.extend(dep for dep in deps if dep[0] not in seen)
    files = dict(sorted(files.items()))
    return CodeDigest(digest=digest_json(files), files=files)


def _direct_dependencies(name: str, path: Path, root: Path, own: str,
                         exclude: tuple[str, ...]) -> tuple[str, list[tuple[str, Path]]]:
    """(digest of ``path``, the in-tree modules its imports name): inside a session, worked out once
    per module, however many stages' closures contain it."""
    session = _session
    key = (name, str(path), str(root), own, exclude)
    if session is not None and key in session["deps"]:
        return session["deps"][key]
    digest, imports = _parse(path)
    is_package = path.name == "__init__.py"
    wanted: list[str] = []
    parts = name.split(".")
    wanted.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run on import
    package = _package_of(name, is_package).split(".") if _package_of(name, is_package) else []
    for level, module, names in imports:
        if level:
            base_parts = package[: len(package) - (level - 1)] if level > 1 else package
            base = ".".join(base_parts + ([module] if module else []))
        else:
            base = module or ""
        if base:
            wanted.append(base)
        wanted.extend(f"{base}.{n}" if base else n for n in names if n != "*")
    deps: list[tuple[str, Path]] = []
    for dotted in dict.fromkeys(wanted):
        top = dotted.split(".")[0]
        if not dotted or top in exclude or dotted == name or (top != own and _other_distribution(top, own, root)):
            continue
        found = _module_file(root, dotted)
        if found is not None:
            deps.append((dotted, found))
    result = (digest, deps)
    if session is not None:
        session["deps"][key] = result
    return result


def changed_files(old: dict[str, str], new: dict[str, str]) -> list[str]:
    """Relative paths whose normalised source differs between two digests (added/removed too)."""
    return sorted(p for p in set(old) | set(new) if old.get(p) != new.get(p))
