"""Shared fixtures: toy workspaces copied to a temp folder and driven through the real CLI."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

TOY = Path(__file__).parent / "toyproject"
REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"


class ToyWorkspace:
    """A copy of tests/toyproject with N generated clips, run through ``python -m pipeline``."""

    def __init__(self, root: Path, n_clips: int = 6):
        self.root = root
        shutil.copytree(TOY, root)
        (root / "raw").mkdir()
        (root / "meta").mkdir()
        for i in range(n_clips):
            self.write_clip(f"c{i}", " ".join(str(i + k) for k in range(4)))
            self.write_meta(f"c{i}", f"label{i % 2}")

    # -- files -----------------------------------------------------------------------
    def write_clip(self, clip: str, text: str) -> None:
        (self.root / "raw" / f"{clip}.txt").write_text(text + "\n")

    def write_meta(self, clip: str, label: str) -> None:
        (self.root / "meta" / f"{clip}.json").write_text(json.dumps({"label": label}))

    def edit(self, rel: str, old: str, new: str) -> None:
        path = self.root / rel
        text = path.read_text()
        assert old in text, f"{old!r} not in {rel}"
        path.write_text(text.replace(old, new))

    def append(self, rel: str, text: str) -> None:
        with open(self.root / rel, "a") as f:
            f.write(text)

    def set_params(self, text: str) -> None:
        self.append("pipeline.toml", "\n" + text + "\n")

    # -- commands --------------------------------------------------------------------
    def cli(self, *args: str, check: bool = True, env: dict | None = None,
            timeout: float = 120) -> subprocess.CompletedProcess:
        full_env = {**os.environ, **(env or {})}
        proc = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(self.root), *args],
                              capture_output=True, text=True, env=full_env, timeout=timeout, cwd=REPO)
        if check and proc.returncode != 0:
            raise AssertionError(f"motionpipe {' '.join(args)} exited {proc.returncode}\n"
                                 f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
        return proc

    def run(self, *args: str, **kw) -> subprocess.CompletedProcess:
        return self.cli("run", *args, **kw)

    def popen(self, *args: str, env: dict | None = None) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "pipeline", "-C", str(self.root), *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, **(env or {})}, cwd=REPO)

    # -- manifest --------------------------------------------------------------------
    def db(self) -> sqlite3.Connection:
        return sqlite3.connect(self.root / ".motionpipe" / "manifest.sqlite")

    def last_run(self) -> int:
        with self.db() as db:
            return db.execute("SELECT MAX(run_id) FROM runs").fetchone()[0]

    def executed(self, run_id: int | None = None) -> set[tuple[str, str]]:
        """(stage, unit) pairs whose action was executed in a run (default: the last)."""
        run_id = run_id or self.last_run()
        with self.db() as db:
            return set(db.execute("SELECT stage, unit FROM actions WHERE run_id=?", (run_id,)))

    def outputs(self) -> dict[tuple[str, str], str]:
        with self.db() as db:
            return {(s, c): d for s, c, d in db.execute("SELECT stage, clip, digest FROM outputs")}

    def content(self) -> dict:
        return manifest_content(self.root)

    def blob(self, digest: str) -> Path:
        return self.root / ".motionpipe" / "cas" / digest[:2] / digest

    def plan(self, *args: str) -> list[dict]:
        return json.loads(self.cli("plan", "--json", *args).stdout)


def manifest_content(root: Path) -> dict:
    """The sorted content rows of the manifest of the workspace at ``root`` (for parity checks)."""
    from pipeline.manifest import Manifest

    m = Manifest(root / ".motionpipe" / "manifest.sqlite", readonly=True)
    try:
        return m.dump_content()
    finally:
        m.close()


@pytest.fixture
def toy(tmp_path: Path) -> ToyWorkspace:
    return ToyWorkspace(tmp_path / "ws")


@pytest.fixture
def make_toy(tmp_path: Path):
    def make(name: str = "ws", n_clips: int = 6) -> ToyWorkspace:
        return ToyWorkspace(tmp_path / name, n_clips)

    return make


def motionpipe(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``python -m pipeline ARGS`` from the repository root; raises with its output when it fails."""
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, cwd=REPO)
    if check and out.returncode != 0:
        raise AssertionError(f"motionpipe {' '.join(args)}: {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out
