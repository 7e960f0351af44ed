"""The command table (stages/cli) and the engine's verify extensions (pipeline.cli.add_verify_extension)."""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from pipeline import cli
from stages import cli as table


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def test_every_entry_is_registered_with_its_help_and_function(monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(cli, "add_plugin_commands", lambda sub: None)
        engine = set(_subparsers(cli.build_parser()).choices)
    top = _subparsers(cli.build_parser())
    assert list(top.choices)[len(engine):] == [e.name for e in table.COMMANDS]
    for path, entry in table.entries():
        sub = top
        for name in path[:-1]:
            sub = _subparsers(sub.choices[name].fill())
        assert entry.help and {a.dest: a.help for a in sub._choices_actions}[entry.name] == entry.help
        parser = sub.choices[path[-1]].fill()
        assert parser.prog == "motionpipe " + " ".join(path)
        assert parser.format_help().startswith(f"usage: {parser.prog} ")
        if isinstance(entry, table.Command):
            module = __import__(entry.module, fromlist=["_"])
            assert parser.get_default("func").__wrapped__ is getattr(module, entry.run)  # user errors as one line
        else:
            assert set(_subparsers(parser).choices) == {c.name for c in entry.commands}


def test_the_table_is_the_only_place_that_creates_parsers():
    """No module of stages/ but stages/cli calls add_parser / add_subparsers / ArgumentParser."""
    calls = []
    for path in sorted((REPO / "stages").rglob("*.py")):
        if path.parent == REPO / "stages" / "cli":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "attr", getattr(node.func, "id", ""))
                if name in ("add_parser", "add_subparsers", "ArgumentParser"):
                    calls.append(f"{path.relative_to(REPO)}:{node.lineno} {name}")
    assert calls == []
    modules = {e.module for _, e in table.entries() if isinstance(e, table.Command)}
    for module in modules | {c.module for c in table.VERIFY_CHECKS}:
        assert (REPO / (module.replace(".", "/") + ".py")).is_file() or \
               (REPO / module.replace(".", "/") / "__init__.py").is_file(), module


def test_add_command_adds_one_entry_of_the_table():
    parser = argparse.ArgumentParser(prog="motionpipe")
    sub = parser.add_subparsers(dest="command", required=True)
    table.add_command(sub, "xpose", "extract-frames")
    assert list(sub.choices) == ["extract-frames"]
    args = parser.parse_args(["extract-frames", "--out", "o"])
    assert args.func.__name__ == "cmd_extract_frames" and args.stride == 4
    with pytest.raises(KeyError, match="no command 'xpose nope'"):
        table.add_command(sub, "xpose", "nope")


def test_building_the_parser_imports_no_command_module_and_nothing_heavy():
    probe = ("import sys, pipeline.cli\n"
             "pipeline.cli.build_parser()\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] in "
             "('numpy', 'torch', 'jax', 'cv2', 'rich', 'schemas', 'dags') or "
             "(m.startswith('stages.') and m not in ('stages.cli', 'stages.cli.datasets'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# -- verify extensions ----------------------------------------------------------------------------
class Probe:
    """A verify extension adding ``--probe CODE``; records the order it ran in."""

    def __init__(self, log: list[str]):
        self.log = log

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--probe", type=int, metavar="CODE")

    def run(self, args: argparse.Namespace) -> int | None:
        if args.probe is None:
            return None
        self.log.append("probe")
        print("probe ran")
        return args.probe


@pytest.fixture
def probe(monkeypatch) -> list[str]:
    log: list[str] = []
    plugins = cli.add_plugin_commands

    def with_probe(sub) -> None:
        plugins(sub)
        ext = Probe(log)
        cli.add_verify_extension(sub, cli.VerifyExtension(add_arguments=ext.add_arguments, run=ext.run))

    monkeypatch.setattr(cli, "add_plugin_commands", with_probe)
    return log


def test_an_extension_runs_before_the_engines_checks_and_the_larger_exit_code_wins(probe, toy, capsys):
    verify = _subparsers(cli.build_parser()).choices["verify"]
    assert "--probe CODE" in verify.format_help() and "--shards DIR" in verify.format_help()
    toy.run()
    assert cli.main(["-C", str(toy.root), "verify", "--probe", "0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "probe ran" and lines[-1].endswith("blobs: all OK")
    assert cli.main(["-C", str(toy.root), "verify", "--probe", "1"]) == 1  # the engine found nothing
    assert cli.main(["-C", str(toy.root), "verify"]) == 0 and probe == ["probe", "probe"]  # not asked for
    digest = next(iter(toy.outputs().values()))
    toy.blob(digest).write_bytes(b"corrupt")
    capsys.readouterr()
    assert cli.main(["-C", str(toy.root), "verify", "--probe", "0"]) == 1  # the engine's problem
    assert capsys.readouterr().out.splitlines()[-1].endswith("blobs: 1 problem(s)")


def test_without_a_workspace_only_the_asked_extensions_run(probe, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["verify", "--probe", "1"]) == 1
    assert capsys.readouterr().out == "probe ran\n"
    assert cli.main(["verify"]) == 2  # the engine's "no pipeline.toml" error, as without extensions
    assert "no pipeline.toml" in capsys.readouterr().err


def test_verify_shards_outside_a_workspace(tmp_path):
    missing = tmp_path / "nowhere"
    out = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(tmp_path), "verify", "--shards", str(missing)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 1 and out.stdout.splitlines()[-1] == f"{missing}: 1 problem(s)", out
    assert "verified" not in out.stdout
