"""Code digests computed in a session: parse results persist in a cache file across processes,
keyed by path, size and mtime with a content check on a miss, and never hide an edit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import codedigest
from pipeline.codedigest import code_digest, digest_session


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "code"
    (root / "labstages").mkdir(parents=True)
    (root / "labstages" / "__init__.py").write_text("")
    (root / "labstages" / "a.py").write_text("from labstages import helper\n\ndef f():\n    return helper.g()\n")
    (root / "labstages" / "helper.py").write_text("def g():\n    return 1\n")
    return root


@pytest.fixture
def parses(monkeypatch):
    """The files actually parsed (everything else came from a cache)."""
    seen: list[str] = []
    real = codedigest._digest_source

    def counting(raw, path):
        seen.append(Path(path).name)
        return real(raw, path)

    monkeypatch.setattr(codedigest, "_digest_source", counting)
    monkeypatch.setattr(codedigest, "_parse_cache", {})  # a fresh process
    return seen


def digest(tree: Path, cache: Path | None) -> codedigest.CodeDigest:
    with digest_session(cache):
        return code_digest("labstages.a", str(tree / "labstages" / "a.py"))


def test_second_process_parses_nothing_and_gets_the_same_digest(tree, tmp_path, parses, monkeypatch):
    cache = tmp_path / "code-digests.json"
    first = digest(tree, cache)
    assert sorted(parses) == ["__init__.py", "a.py", "helper.py"]
    assert set(json.loads(cache.read_text())["files"]) == {str(p) for p in (tree / "labstages").iterdir()}
    monkeypatch.setattr(codedigest, "_parse_cache", {})  # as a new invocation would start
    parses.clear()
    again = digest(tree, cache)
    assert parses == [] and again == first
    assert again == code_digest("labstages.a", str(tree / "labstages" / "a.py"))  # no session: same value


def test_touched_file_is_hashed_not_parsed_and_an_edit_is_seen(tree, tmp_path, parses, monkeypatch):
    cache = tmp_path / "code-digests.json"
    first = digest(tree, cache)
    helper = tree / "labstages" / "helper.py"
    st = helper.stat()
    os.utime(helper, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))  # a checkout: same bytes, new mtime
    monkeypatch.setattr(codedigest, "_parse_cache", {})
    parses.clear()
    assert digest(tree, cache) == first and parses == []
    helper.write_text("def g():\n    return 2\n")  # a real edit (size unchanged)
    os.utime(helper, ns=(st.st_atime_ns, st.st_mtime_ns + 9_000_000_000))
    monkeypatch.setattr(codedigest, "_parse_cache", {})
    edited = digest(tree, cache)
    assert parses == ["helper.py"] and edited.digest != first.digest
    assert codedigest.changed_files(first.files, edited.files) == ["labstages/helper.py"]


def test_an_edit_after_a_session_is_seen_by_a_call_outside_one(tree, tmp_path):
    """Only a session reuses results without a stat; a later call stats the files again."""
    cache = tmp_path / "code-digests.json"
    first = digest(tree, cache)
    helper = tree / "labstages" / "helper.py"
    helper.write_text("def g():\n    return 3\n")
    assert code_digest("labstages.a", str(tree / "labstages" / "a.py")).digest != first.digest


@pytest.mark.parametrize("content", ["", "{not json", '{"version": 0, "files": {}}', '["a list"]'])
def test_a_broken_cache_file_is_rebuilt(tree, tmp_path, content, parses):
    cache = tmp_path / "code-digests.json"
    cache.write_text(content)
    first = digest(tree, cache)
    assert sorted(parses) == ["__init__.py", "a.py", "helper.py"]
    assert json.loads(cache.read_text())["version"] == codedigest._CACHE_VERSION
    assert first == code_digest("labstages.a", str(tree / "labstages" / "a.py"))


def test_a_cache_file_that_cannot_be_written_is_only_slower(tree, tmp_path):
    first = digest(tree, tmp_path / "no-such-folder" / "code-digests.json")
    assert first == code_digest("labstages.a", str(tree / "labstages" / "a.py"))
    assert not (tmp_path / "no-such-folder").exists()


def test_no_op_run_writes_and_then_reuses_the_store_cache(toy):
    toy.cli("run")
    cache = toy.root / ".motionpipe" / "code-digests.json"
    files = json.loads(cache.read_text())["files"]
    assert any(p.endswith("toystages/parse.py") for p in files)
    before = cache.stat().st_mtime_ns
    assert "no-op" in toy.cli("run").stdout
    assert cache.stat().st_mtime_ns == before  # nothing new to store
    toy.append("code/toystages/helpers.py", "\nEXTRA = 1\n")  # a real edit reruns what imports it
    out = toy.cli("plan").stdout
    assert "code of toystages/helpers.py changed" in out


def test_nested_sessions_share_the_outer_one(tree, tmp_path, parses):
    cache = tmp_path / "code-digests.json"
    with digest_session(cache):
        with digest_session(None):
            code_digest("labstages.a", str(tree / "labstages" / "a.py"))
        assert not cache.exists()  # written when the outer session ends
    assert cache.exists()


def test_cache_is_used_by_a_real_second_process(tree, tmp_path):
    cache = tmp_path / "code-digests.json"
    script = ("import sys; from pipeline import codedigest as c; from pathlib import Path\n"
              "calls = []\nreal = c._digest_source\nc._digest_source = lambda r, p: calls.append(p) or real(r, p)\n"
              f"with c.digest_session(Path({str(cache)!r})):\n"
              f"    d = c.code_digest('labstages.a', {str(tree / 'labstages' / 'a.py')!r})\n"
              "print(len(calls), d.digest)\n")
    runs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]
    assert runs[0][0] == "3" and runs[1][0] == "0" and runs[0][1] == runs[1][1]
