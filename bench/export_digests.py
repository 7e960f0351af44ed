"""The sha256 of every file each export writes from a fresh ``init --synthetic`` workspace.

A structural change must leave these bytes as they are (issue 20): run this before and after and
compare the two lists (``--compare OLD.txt``). It builds the ``all`` DAG, then writes
``export shards`` for each view, ``export hml3d``, ``export dsag-h5`` for both Xpose DAGs and
``export actor-pkl`` for each ACTOR view and source; one line per file, ``sha256  export/path``,
sorted, and a last line with the digest of the whole list.

    .venv/bin/python bench/export_digests.py build/export-digests [--compare before.txt]
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

VIEWS = ("hml263", "actor", "actor_humanact12", "actor_uestc", "actor_babel", "dsag", "dsag_ha12",
         "t2m_codes")
ACTOR_EXPORTS = (("actor", "humanact12_actor"), ("actor", "uestc"), ("actor_humanact12", None),
                 ("actor_uestc", None), ("actor_babel", None))


def motionpipe(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pipeline", *args], check=True, stdout=subprocess.DEVNULL)


def build(folder: Path) -> Path:
    """A fresh synthetic workspace in ``folder/ws``, its ``all`` DAG run, every export written
    under ``folder/exports``; returns that folder."""
    if folder.exists():
        shutil.rmtree(folder)
    ws, out = folder / "ws", folder / "exports"
    motionpipe("init", str(ws), "--synthetic")
    motionpipe("-C", str(ws), "run", "--dag", "all")
    for view in VIEWS:
        motionpipe("-C", str(ws), "export", "shards", "--view", view, "--out", str(out / "shards" / view))
    motionpipe("-C", str(ws), "export", "hml3d", "--out", str(out / "hml3d"))
    for dag in ("ntu_xpose", "humanact12_xpose"):
        motionpipe("-C", str(ws), "export", "dsag-h5", "--dag", dag, "--out", str(out / f"dsag-{dag}.h5"))
    for view, source in ACTOR_EXPORTS:
        name = f"actor-{view}" + (f"-{source}" if source else "") + ".pkl"
        extra = ["--source", source] if source else []
        motionpipe("-C", str(ws), "export", "actor-pkl", "--view", view, *extra, "--out", str(out / name))
    return out


def digests(out: Path) -> list[str]:
    lines = []
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        lines.append(f"{hashlib.sha256(path.read_bytes()).hexdigest()}  {path.relative_to(out).as_posix()}")
    whole = hashlib.sha256("\n".join(lines).encode()).hexdigest()
    return lines + [f"{whole}  (all {len(lines)} files)"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--compare", type=Path, help="an earlier list; exit 1 when any line differs")
    args = parser.parse_args(argv)
    lines = digests(build(args.folder))
    (args.folder / "digests.txt").write_text("\n".join(lines) + "\n")
    print(lines[-1])
    if args.compare:
        old = args.compare.read_text().splitlines()
        differ = sorted(set(old) ^ set(lines))
        for line in differ:
            print(("- " if line in old else "+ ") + line)
        print("same bytes" if not differ else f"{len(differ)} lines differ")
        return 1 if differ else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
