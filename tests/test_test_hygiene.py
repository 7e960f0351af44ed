"""Test hygiene: every test file collects alone, as ``pytest FILE`` and as ``python -m pytest FILE``,
and a test skips only for a missing optional package, a missing ../shared (samples and oracle outputs)
or a missing external program (Chromium, make, zstd), never where this project's own code regressed.

How test files share code: in pytest's default "prepend" import mode a test file's folder without an
``__init__.py`` (tests/) goes to the front of sys.path and conftest.py is the top-level module
``conftest``, so ``from conftest import REPO`` and the helper modules beside the tests
(``report_workspace``, ``synthetic_body_model``) import under both forms. The package ``tests``
exists only where the current folder is on sys.path: ``python -m pytest`` puts it there, the
``pytest`` script does not, so ``from tests.conftest import ...`` fails under ``pytest FILE`` (and
under ``python -m`` loads conftest a second time, as another module). A tests/__init__.py would
rename every test module (``tests.conftest``) and break ``from conftest import`` instead."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
OWN = {p.rstrip("*.") for p in PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]}
SIBLINGS = {p.stem for p in TESTS.glob("*.py")}  # conftest and the helper modules: top-level modules
PROGRAMS = {"chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "make", "zstd"}
ENV_VARS = {"MOTIONPIPE_CHROMIUM"}
SHARED_RE = re.compile(r"(\.\./|/work/)shared\b")
COLLECT = ("tests/test_xpose_fingers.py", "tests/test_cli.py")  # once `tests.conftest`, and `conftest`


def suite_files() -> list[Path]:
    """The modules in tests/ (test files, conftest.py, the helper modules)."""
    return sorted(TESTS.glob("*.py"))


# -- imports ---------------------------------------------------------------------------------------
def import_problems(path: Path) -> list[str]:
    """Imports in a tests/ module that work under ``python -m pytest`` only (the cwd on sys.path)."""
    problems = []
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            problems.append(f"{path.name}:{node.lineno}: relative import (tests/ is not a package)")
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            if top in OWN or top in SIBLINGS:
                continue
            if top == "tests" or (REPO / top).is_dir() or (REPO / f"{top}.py").is_file():
                problems.append(f"{path.name}:{node.lineno}: `{name}` is importable only with the repository "
                                f"root on sys.path (python -m pytest), not under `pytest {path.name}`; "
                                "import conftest's names with `from conftest import ...`")
    return problems


def test_no_test_module_imports_what_only_python_m_pytest_finds():
    problems = [p for f in suite_files() for p in import_problems(f)]
    assert problems == []


def test_import_check_catches_tests_package_imports(tmp_path):
    bad = tmp_path / "test_bad.py"
    bad.write_text("import numpy\nfrom conftest import REPO\nfrom stages.xpose import fingers\n"
                   "from tests.conftest import SHARED\nimport tests.conftest\nfrom . import conftest\n"
                   "from bench._toy import best_time\n")
    problems = import_problems(bad)
    assert [p.split(":")[1] for p in problems] == ["4", "5", "6", "7"]
    assert "tests.conftest" in problems[0] and "relative import" in problems[2] and "bench._toy" in problems[3]


def test_tests_is_no_package_and_pytest_imports_in_prepend_mode():
    """What ``from conftest import`` relies on: tests/ has no __init__.py and no configuration switches
    pytest to the ``importlib`` import mode (which puts no test folder on sys.path)."""
    assert not (TESTS / "__init__.py").exists()
    addopts = PYPROJECT["tool"]["pytest"]["ini_options"].get("addopts", "")
    assert "import-mode" not in addopts or "import-mode=prepend" in addopts, addopts
    for folder in (REPO, TESTS):  # files that would take precedence over pyproject.toml
        for name in ("pytest.ini", ".pytest.ini"):
            assert not (folder / name).exists(), folder / name
        for name, section in (("tox.ini", "[pytest]"), ("setup.cfg", "[tool:pytest]")):
            assert not (folder / name).is_file() or section not in (folder / name).read_text()


# -- collection under both invocations ---------------------------------------------------------------
def invocations() -> dict[str, list[str]]:
    """``pytest FILE`` (the console script beside this interpreter: no cwd on sys.path; ``python -P -m
    pytest`` is the same where there is no such script) and ``python -m pytest FILE`` (cwd first)."""
    script = Path(sys.executable).parent / "pytest"
    shebang = script.read_text(errors="replace").partition("\n")[0] if script.is_file() else ""
    ours = shebang.startswith("#!") and Path(shebang[2:].strip()).parent == script.parent  # this venv's
    return {"pytest FILE": [str(script)] if ours else [sys.executable, "-P", "-m", "pytest"],
            "python -m pytest FILE": [sys.executable, "-m", "pytest"]}


def collect(cmd: list[str], files: tuple[str, ...], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONSAFEPATH", "PYTEST_ADDOPTS", "PYTEST_PLUGINS")}
    return subprocess.run([*cmd, "--collect-only", "-q", "-p", "no:cacheprovider", *files],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


def node_ids(out: str) -> list[str]:
    return [line for line in out.splitlines() if "::" in line]


def test_test_files_collect_under_both_invocations():
    ids = {}
    for form, cmd in invocations().items():
        proc = collect(cmd, COLLECT, REPO)
        errors = "\n".join(line for line in proc.stdout.splitlines() if "::" not in line)  # not the ids
        assert proc.returncode == 0, f"{form}: {errors[-3000:]}\n{proc.stderr[-3000:]}"
        ids[form] = node_ids(proc.stdout)
        for f in COLLECT:
            assert any(i.startswith(f"{f}::") for i in ids[form]), f"{form}: nothing collected from {f}"
    assert ids["pytest FILE"] == ids["python -m pytest FILE"]


def test_the_invocations_differ_where_tests_is_imported_as_a_package(tmp_path):
    """The control: in a tiny project, ``from tests.conftest import`` collects only under ``python -m``,
    ``from conftest import`` under both, so the collection test above tells the two forms apart."""
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "conftest.py").write_text("X = 1\n")
    for name, line in (("via_package", "from tests.conftest import X"), ("via_conftest", "from conftest import X")):
        (tmp_path / "tests" / f"test_{name}.py").write_text(f"{line}\n\n\ndef test_x():\n    assert X == 1\n")
    rc = {}
    for form, cmd in invocations().items():
        for name in ("via_package", "via_conftest"):
            proc = collect(cmd, (f"tests/test_{name}.py",), tmp_path)
            rc[form, name] = proc.returncode
            if proc.returncode:
                assert "No module named 'tests'" in proc.stdout, proc.stdout
    assert rc == {("pytest FILE", "via_package"): 2, ("pytest FILE", "via_conftest"): 0,
                  ("python -m pytest FILE", "via_package"): 0, ("python -m pytest FILE", "via_conftest"): 0}


# -- skips -----------------------------------------------------------------------------------------
@dataclass
class Skip:
    where: str
    kind: str | None  # "package", "shared", "program"; None with a problem
    problem: str | None
    reason: str


def _canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


@cache
def required_modules() -> frozenset[str]:
    """Top-level modules of pyproject's required dependencies (not the optional ones): a test needs
    no skip for them, their absence is a broken environment."""
    deps = {_canon(re.match(r"[A-Za-z0-9._-]+", d).group()) for d in PYPROJECT["project"]["dependencies"]}
    mods = {d.replace("-", "_") for d in deps}
    mods |= {m for m, dists in metadata.packages_distributions().items() if any(_canon(d) in deps for d in dists)}
    return frozenset(mods)


def _text(node: ast.AST | None) -> str:
    if node is None:
        return ""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
    return ast.unparse(node)


def _is_pytest(node: ast.AST) -> bool:
    """``pytest`` or ``pytest.mark``."""
    return (isinstance(node, ast.Name) and node.id == "pytest") or (
        isinstance(node, ast.Attribute) and node.attr == "mark" and _is_pytest(node.value))


def _classify(cond: ast.AST, reason: str, assigns: dict[str, ast.AST], own: set[str]) -> tuple[str | None, str | None]:
    nodes, seen = [cond], set()
    for node in nodes:  # follow module-level names the condition uses (CHROMIUM = ..., needs = ...)
        for sub in ast.walk(node):
            if isinstance(sub, ast.Name) and sub.id in assigns and sub.id not in seen:
                seen.add(sub.id)
                nodes.append(assigns[sub.id])
    subs = [s for n in nodes for s in ast.walk(n)]
    names = {s.id for s in subs if isinstance(s, ast.Name)} | {s.attr for s in subs if isinstance(s, ast.Attribute)}
    strings = {s.value for s in subs if isinstance(s, ast.Constant) and isinstance(s.value, str)}
    called = {s.func.id for s in subs if isinstance(s, ast.Call) and isinstance(s.func, ast.Name)}
    if called & own:
        return None, f"the condition calls the project's own code ({', '.join(sorted(called & own))})"
    if "which" in names:
        programs = strings - ENV_VARS
        if not programs or not programs <= PROGRAMS:
            return None, f"looks for programs {sorted(programs)}, not only {sorted(PROGRAMS)}"
        return ("program", None) if "not installed" in reason else (None, "the reason does not say 'not installed'")
    if "find_spec" in names:
        required = {s for s in strings if s.split(".")[0] in required_modules() | OWN}
        if not strings or required:
            return None, f"skips on a required dependency or our own package ({sorted(required)})"
        return ("package", None) if "not installed" in reason else (None, "the reason does not say 'not installed'")
    if names & {"exists", "is_file", "is_dir"}:
        return ("shared", None) if SHARED_RE.search(reason) else (None, "a path skip whose reason names no ../shared")
    return None, "not a missing optional package, ../shared or external program"


def skips(path: Path) -> list[Skip]:
    """Every skip or xfail in a module, classified from the condition it sits under and its reason."""
    tree = ast.parse(path.read_text(), str(path))
    parent = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    assigns = {t.id: n.value for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
               if isinstance(t, ast.Name)}
    own = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
           and n.module.split(".")[0] in OWN | {"conftest"} for a in n.names}
    found = []
    for node in ast.walk(tree):
        where = f"{path.name}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.ImportFrom) and node.module in ("pytest", "unittest", "_pytest.outcomes"):
            for a in node.names:
                if "skip" in a.name.lower() or "xfail" in a.name.lower():
                    found.append(Skip(where, None, f"imports {a.name}: use pytest.{a.name} (checked here)", ""))
            continue
        if not isinstance(node, ast.Attribute):
            continue
        if isinstance(node.value, ast.Name) and node.value.id == "unittest" and node.attr.startswith("skip"):
            found.append(Skip(where, None, "unittest skips are not allowed", ""))
            continue
        if not (_is_pytest(node.value) and node.attr in ("skip", "skipif", "importorskip", "xfail")):
            continue
        call = parent.get(node)
        if not (isinstance(call, ast.Call) and call.func is node):
            found.append(Skip(where, None, f"pytest.{node.attr} used other than called with a condition", ""))
            continue
        kw = {k.arg: k.value for k in call.keywords}
        if node.attr == "xfail" or (node.attr == "skip" and isinstance(node.value, ast.Attribute)):
            found.append(Skip(where, None, "an unconditional skip or xfail", _text(kw.get("reason"))))
        elif node.attr == "importorskip":
            module = _text(call.args[0] if call.args else kw.get("modname"))
            if module.split(".")[0] in required_modules() | OWN:
                found.append(Skip(where, None, f"importorskip of a required dependency or our own ({module})", ""))
            else:
                found.append(Skip(where, "package", None, f"{module} is not installed"))
        elif node.attr == "skipif":
            reason = _text(kw.get("reason"))
            if not call.args:
                found.append(Skip(where, None, "skipif without a condition", reason))
            else:
                found.append(Skip(where, *_classify(call.args[0], reason, assigns, own), reason))
        else:  # pytest.skip(reason) inside an `if`
            reason = _text(call.args[0] if call.args else kw.get("reason"))
            up = parent.get(call)
            while up is not None and not isinstance(up, (ast.If, ast.FunctionDef, ast.Module)):
                up = parent.get(up)
            if not isinstance(up, ast.If):
                found.append(Skip(where, None, "an unconditional skip", reason))
            else:
                found.append(Skip(where, *_classify(up.test, reason, assigns, own), reason))
    return found


def test_every_skip_is_for_a_missing_optional_package_shared_or_an_external_program():
    found = [s for f in suite_files() for s in skips(f)]
    problems = [f"{s.where}: {s.problem} (reason: {s.reason!r})" for s in found if s.problem]
    assert problems == []
    kinds = Counter(s.kind for s in found)  # the scan does see this suite's skips
    assert kinds["shared"] >= 15 and kinds["package"] >= 4 and kinds["program"] >= 3, kinds


def _skips_in(tmp_path: Path, src: str) -> list[Skip]:
    path = tmp_path / "test_example.py"
    path.write_text("import importlib.util\nimport shutil\n\nimport pytest\n" + src)
    return skips(path)


@pytest.mark.parametrize("src,problem", [
    ('from conftest import motionpipe\ndef test_a():\n    if motionpipe("report", "--help").returncode:\n'
     '        pytest.skip("`motionpipe report` is not available yet")\n', "own code"),
    ('def test_a():\n    if "xpose.cli" not in open("stages/cli/datasets.py").read():\n'
     '        pytest.skip("stages/cli/datasets.py does not register stages.cli.xpose yet")\n', "not a missing"),
    ('torch = pytest.importorskip("torch")\n', "required dependency"),
    ('needs = pytest.mark.skipif(importlib.util.find_spec("smplx") is None, reason="smplx is not installed")\n',
     "required dependency"),
    ('from stages.report.browser import find_chromium\n'
     'pytestmark = pytest.mark.skipif(find_chromium() is None, reason="Chromium is not installed")\n', "own code"),
    ('from stages.export.tagger import _spacy_nlp\ndef test_a():\n    if _spacy_nlp() is None:\n'
     '        pytest.skip("en_core_web_sm is not installed")\n', "own code"),
    ('def test_a(p):\n    if not p.exists():\n        pytest.skip(f"{p} is absent")\n', "names no ../shared"),
    ('def test_a():\n    pytest.skip("for now")\n', "unconditional"),
    ('@pytest.mark.skip(reason="flaky")\ndef test_a():\n    pass\n', "unconditional"),
    ('@pytest.mark.xfail\ndef test_a():\n    pass\n', "other than called"),
    ('def test_a():\n    pytest.xfail("broken")\n', "unconditional"),
    ('from pytest import skip\n', "imports skip"),
    ('@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed")\ndef test_a():\n'
     '    pass\n', "looks for programs"),
])
def test_the_skip_check_rejects(tmp_path, src, problem):
    found = _skips_in(tmp_path, src)
    assert len(found) == 1 and found[0].kind is None and problem in found[0].problem, found


@pytest.mark.parametrize("src,kind", [
    ('dask = pytest.importorskip("distributed")\n', "package"),
    ('OK = importlib.util.find_spec("spacy") is not None\ndef test_a():\n    if not OK:\n'
     '        pytest.skip("spacy is not installed")\n', "package"),
    ('def test_a(p):\n    if not p.is_file():\n        pytest.skip(f"{p} is absent (../shared)")\n', "shared"),
    ('@pytest.mark.skipif(shutil.which("zstd") is None, reason="zstd is not installed")\ndef test_a():\n'
     '    pass\n', "program"),
])
def test_the_skip_check_accepts(tmp_path, src, kind):
    found = _skips_in(tmp_path, src)
    assert [(s.kind, s.problem) for s in found] == [(kind, None)]
