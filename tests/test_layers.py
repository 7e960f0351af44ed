"""The layers of stages/ (docs/engine.md, "Layers of stages/"): packages only, imports go down
(libraries import neither the engine, a stage module nor a command), and no import circle among
the project's modules (every import statement counts, also one inside a function)."""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "stages", "schemas", "dags")
LIBRARIES = {"readers", "features", "geometry", "body", "xpose", "models", "training", "shards", "evaluation",
             "preview", "synth", "export"}
STAGE_MODULES = {"datasets", "steps"}
COMMANDS = {"cli"}


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            rel = path.relative_to(REPO).with_suffix("")
            found[".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)] = path
    return found


def _imports(module: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules ``module`` imports (the longest known prefix of each name)."""
    def resolve(name: str) -> str | None:
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name or None

    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(filter(None, (resolve(a.name) for a in node.names)))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            for alias in node.names:
                target = resolve(f"{base}.{alias.name}") if f"{base}.{alias.name}" in known else resolve(base)
                if target:
                    out.add(target)
    out.discard(module)
    return out


def test_stages_top_level_holds_only_packages():
    loose = sorted(p.name for p in (REPO / "stages").iterdir() if p.suffix == ".py" and p.name != "__init__.py")
    assert loose == []
    packages = {p.name for p in (REPO / "stages").iterdir() if (p / "__init__.py").exists()}
    assert packages == LIBRARIES | STAGE_MODULES | COMMANDS | {"report"}, "a new package needs a layer here"


def test_libraries_import_neither_the_engine_nor_stage_modules_nor_commands():
    known = _modules()
    wrong = []
    for module, path in known.items():
        parts = module.split(".")
        if parts[0] != "stages" or len(parts) < 2:
            continue
        for target in _imports(module, path, known):
            layer = target.split(".")[1] if target.startswith("stages.") and "." in target else target.split(".")[0]
            if parts[1] in LIBRARIES and (target.startswith(("pipeline", "dags")) or layer in STAGE_MODULES | COMMANDS
                                          or target.startswith("stages.report")):
                wrong.append(f"{module} -> {target}")
            if parts[1] in STAGE_MODULES and (layer in COMMANDS or target.startswith("dags")):
                wrong.append(f"{module} -> {target}")
    assert wrong == []


def test_no_import_circle():
    known = _modules()
    graph = {m: _imports(m, p, known) for m, p in known.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert circles == []
