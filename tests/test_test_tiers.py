"""The two test tiers: ``make test`` runs every test, ``make check`` runs ``pytest -m "not slow"``.

Which tests are ``slow`` is decided in one place, the tables of tests/conftest.py: every test module is
in exactly one of FAST and FULL_ONLY, and SLOW_TESTS names single tests of FAST modules that are
left to the full tier. A new test file fails here until it is put in one of the tables."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import conftest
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


def test_the_hook_marks_full_only_modules_and_listed_tests_slow():
    """conftest's hook marks every test of a FULL_ONLY module and each SLOW_TESTS test, nothing else."""
    class Item:
        def __init__(self, module: str, name: str, param: str = ""):
            self.path, self.originalname, self.name = TESTS / module, name, name + param
            self.markers: list[str] = []

        def add_marker(self, mark):
            self.markers.append(mark.name)

    slow_one = next(iter(SLOW_TESTS)) if SLOW_TESTS else None
    full = next(iter(FULL_ONLY))
    items = [Item("test_units.py", "test_x"), Item(full, "test_y", "[1]"), Item(full, "test_z"),
             Item("test_units.py", "test_x", "[a]"), Item("test_units.py", "test_x")]
    items[-1].path = TESTS.parent / "elsewhere" / "test_units.py"  # not this suite's: left alone
    if slow_one:
        items.append(Item(*slow_one.split("::"), "[p]"))
    conftest.pytest_collection_modifyitems(None, items)
    assert [i.markers for i in items[:5]] == [[], ["slow"], ["slow"], [], []]
    assert not slow_one or items[5].markers == ["slow"]


def test_make_check_does_not_import_the_full_tier_modules():
    class Config:
        def __init__(self, expr):
            self.expr = expr

        def getoption(self, name, default=None):
            return self.expr if name == "markexpr" else default

    assert conftest.pytest_ignore_collect(TESTS / "test_demo.py", Config("not slow")) is True
    assert conftest.pytest_ignore_collect(TESTS / "test_units.py", Config("not slow")) is None
    assert conftest.pytest_ignore_collect(TESTS / "test_demo.py", Config("")) is None  # make test: everything
