"""``requirements.lock`` installs on any machine: plain ``name==version`` pins only, and the same
versions as every pin of ``pyproject.toml`` (docs/environment.md says how to regenerate it)."""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LOCK = Path(os.environ.get("MOTIONPIPE_LOCK_FILE", REPO / "requirements.lock"))  # `make lock` checks its new one
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([0-9][A-Za-z0-9.!]*)(\+[A-Za-z0-9.]+)?$")
REQUIREMENT = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?\s*(==\s*([^;,\s]+))?")


def canonical(name: str) -> str:
    """PEP 503 name normalisation (``PyYAML`` == ``pyyaml``, ``kornia_rs`` == ``kornia-rs``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_problems(text: str) -> list[str]:
    """Every line of a lock that is not a plain pin (a URL, a path, a VCS reference, a range...)."""
    problems = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if not PIN.match(line):
            problems.append(f"requirements.lock:{number}: {line!r} is not a plain name==version pin")
    return problems


def lock_versions(text: str) -> dict[str, str]:
    """canonical name -> public version (a ``+cpu`` local tag dropped)."""
    found = {}
    for line in text.splitlines():
        match = PIN.match(line.strip())
        if match:
            found[canonical(match.group(1))] = match.group(2)
    return found


def pyproject_requirements(pyproject: dict) -> list[str]:
    project = pyproject["project"]
    reqs = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        reqs.extend(extra)
    reqs.extend(pyproject.get("build-system", {}).get("requires", []))
    return reqs


def disagreements(pyproject: dict, locked: dict[str, str]) -> list[str]:
    """Names pyproject requires that the lock lacks, and ``==`` pins the lock contradicts."""
    problems = []
    for req in pyproject_requirements(pyproject):
        match = REQUIREMENT.match(req)
        assert match, f"pyproject.toml: cannot read requirement {req!r}"
        name, pinned = canonical(match.group(1)), match.group(4)
        if name not in locked:
            problems.append(f"{req!r}: {name} is not in requirements.lock")
        elif pinned is not None and pinned.split("+")[0] != locked[name]:
            problems.append(f"{req!r}: requirements.lock pins {name}=={locked[name]}")
    return problems


def test_every_lock_line_is_a_plain_pin():
    assert lock_problems(LOCK.read_text()) == []


def test_lock_and_pyproject_agree():
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    locked = lock_versions(LOCK.read_text())
    assert disagreements(pyproject, locked) == []


def test_torch_is_the_cpu_wheel_on_disk():
    assert lock_versions(LOCK.read_text())["torch"] == "2.13.0"


@pytest.mark.parametrize("line", [
    "PyYAML @ file:///tmp/x/pyyaml-6.0.5-cp311-cp311-manylinux2014_x86_64.whl#sha256=de71",
    "webdataset @ https://example.org/webdataset-1.0.2-py3-none-any.whl",
    "./wheels/zstandard-0.26.0-cp311-cp311-manylinux2014_x86_64.whl",
    "/opt/wheels/braceexpand-0.1.7-py2.py3-none-any.whl",
    "-e git+https://github.com/example/repo.git#egg=repo",
    "repo @ git+https://github.com/example/repo.git@v1",
    "numpy>=2.0",
    "numpy",
    "-r other.txt",
])
def test_a_url_path_vcs_or_range_line_is_refused(line):
    assert lock_problems(f"numpy==2.4.6\n{line}\n") == [f"requirements.lock:2: {line!r} is not a plain name==version pin"]


def test_local_version_tags_are_allowed():
    assert lock_problems("torch==2.13.0+cpu\nnumpy==2.4.6\n") == []


def test_a_pin_that_disagrees_with_pyproject_is_found():
    pyproject = {"project": {"dependencies": ["h5py==3.16.0", "numpy"],
                             "optional-dependencies": {"dask": ["dask[distributed]==2026.11.0"]}},
                 "build-system": {"requires": ["setuptools==84.2.1"]}}
    locked = {"h5py": "3.15.0", "dask": "2026.11.0", "setuptools": "84.2.1"}
    assert disagreements(pyproject, locked) == [
        "'h5py==3.16.0': requirements.lock pins h5py==3.15.0",
        "'numpy': numpy is not in requirements.lock",
    ]
