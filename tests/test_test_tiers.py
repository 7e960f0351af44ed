"""The two test tiers: ``make test`` runs every test, ``make check`` runs ``pytest -m "not slow"``.

Which tests are ``slow`` is decided in one place, the tables of tests/conftest.py: every test module is
in exactly one of FAST and FULL_ONLY, and SLOW_TESTS names single tests of FAST modules that are
left to the full tier. A new test file fails here until it is put in one of the tables."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from conftest import FAST, FULL_ONLY, SLOW_TESTS

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
MODULES = {p.name for p in TESTS.glob("test_*.py")}


def test_every_test_module_is_in_exactly_one_tier():
    both = FAST & FULL_ONLY.keys()
    neither = MODULES - FAST - FULL_ONLY.keys()
    assert not both, f"in both FAST and FULL_ONLY of tests/conftest.py: {sorted(both)}"
    assert not neither, (f"not classified: {sorted(neither)}; add each to FAST (make check: engine, schemas, "
                         "readers, features, fast) or FULL_ONLY (make test only) in tests/conftest.py")


def test_the_tables_name_only_modules_and_tests_that_exist():
    gone = (FAST | FULL_ONLY.keys()) - MODULES
    assert not gone, f"tests/conftest.py's tier tables name modules that no longer exist: {sorted(gone)}"
    problems = []
    for key, why in SLOW_TESTS.items():
        module, _, name = key.partition("::")
        if module not in FAST:
            problems.append(f"{key}: {module} is not a FAST module (a FULL_ONLY module is slow as a whole)")
            continue
        tree = ast.parse((TESTS / module).read_text())
        if name not in {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}:
            problems.append(f"{key}: {module} has no test function {name}")
        if not why:
            problems.append(f"{key}: no reason given")
    assert problems == []
    assert all(FULL_ONLY.values()), "every FULL_ONLY module says why"


def test_the_marker_is_registered_and_make_check_selects_by_it():
    ini = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert any(m.split(":")[0].strip() == "slow" for m in ini["markers"]), ini["markers"]
    makefile = (REPO / "Makefile").read_text()
    check = re.search(r"^check:.*\n((?:\t.*\n)+)", makefile, re.M)
    assert check and '-m pytest -q -m "not slow"' in check.group(1), "make check runs pytest -m \"not slow\""
    test = re.search(r"^test:.*\n((?:\t.*\n)+)", makefile, re.M)
    assert test and "-m pytest -q\n" in test.group(1), "make test stays the whole suite"


def test_collection_marks_full_only_modules_and_listed_tests_slow():
    """``-m "not slow"`` keeps a FAST module's tests (less any in SLOW_TESTS) and drops a FULL_ONLY module."""
    fast, full = "test_resample.py", "test_report_browser.py"
    assert fast in FAST and full in FULL_ONLY
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS", "PYTEST_PLUGINS")}

    def ids(*marker: str) -> list[str]:
        proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                               *marker, f"tests/{fast}", f"tests/{full}"],
                              capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
        assert proc.returncode in (0, 5), proc.stdout[-3000:] + proc.stderr[-3000:]
        return [line for line in proc.stdout.splitlines() if "::" in line]

    everything, check = ids(), ids("-m", "not slow")
    assert any(i.startswith(f"tests/{full}::") for i in everything)
    assert check == [i for i in everything if i.startswith(f"tests/{fast}::")
                     and f"{fast}::{i.split('::')[1].split('[')[0]}" not in SLOW_TESTS]
    assert check
