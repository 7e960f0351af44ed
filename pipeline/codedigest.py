"""Code digests: AST-normalised source of a module and its transitive in-repo imports.

A stage's code digest covers the stage's own module and every module it imports, directly or
not, that lives under the same code root (the folder holding its top-level package), except
the engine itself and packages of other installed distributions. Sources are parsed, docstrings dropped and the AST dumped without line
numbers, so comment, docstring and formatting edits leave the digest unchanged while any edit
to a helper changes it.
"""

from __future__ import annotations

import ast
import functools
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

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


_parse_cache: dict[tuple[str, int, int], tuple[str, list[tuple[int, str | None, list[str]]]]] = {}


def _parse(path: Path) -> tuple[str, list[tuple[int, str | None, list[str]]]]:
    """Normalised digest of one file and its import statements (level, module, names)."""
    st = path.stat()
    cache_key = (str(path), st.st_mtime_ns, st.st_size)
    hit = _parse_cache.get(cache_key)
    if hit is not None:
        return hit
    tree = ast.parse(path.read_bytes(), filename=str(path))
    _strip_docstrings(tree)
    digest = sha256_text(ast.dump(tree, annotate_fields=False, include_attributes=False))
    imports: list[tuple[int, str | None, list[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports.extend((0, alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            imports.append((node.level, node.module, [alias.name for alias in node.names]))
    _parse_cache[cache_key] = (digest, imports)
    return digest, imports


def code_root(module_name: str, module_file: str) -> Path:
    """Folder that holds the top-level package of ``module_name``."""
    path = Path(module_file).resolve()
    depth = module_name.count(".") + (1 if path.name == "__init__.py" else 0)
    root = path.parent
    for _ in range(depth):
        root = root.parent
    return root


def _module_file(root: Path, dotted: str) -> Path | None:
    base = root.joinpath(*dotted.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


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
    """Digest of a module and its transitive in-repo imports (see module docstring)."""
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
        digest, imports = _parse(path)
        files[path.relative_to(root).as_posix()] = digest
        is_package = path.name == "__init__.py"
        wanted: list[str] = []
        parts = name.split(".")
        wanted.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run on import
        for level, module, names in imports:
            if level:
                package = _package_of(name, is_package).split(".") if _package_of(name, is_package) else []
                base_parts = package[: len(package) - (level - 1)] if level > 1 else package
                base = ".".join(base_parts + ([module] if module else []))
            else:
                base = module or ""
            if base:
                wanted.append(base)
            wanted.extend(f"{base}.{n}" if base else n for n in names if n != "*")
        for dotted in wanted:
            top = dotted.split(".")[0]
            if not dotted or top in exclude or dotted in seen or (top != own and _other_distribution(top, own, root)):
                continue
            found = _module_file(root, dotted)
            if found is not None:
                queue.append((dotted, found))
    files = dict(sorted(files.items()))
    return CodeDigest(digest=digest_json(files), files=files)


def changed_files(old: dict[str, str], new: dict[str, str]) -> list[str]:
    """Relative paths whose normalised source differs between two digests (added/removed too)."""
    return sorted(p for p in set(old) | set(new) if old.get(p) != new.get(p))
