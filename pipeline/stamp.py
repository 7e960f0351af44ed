"""A digest of a workspace's current state, for steps after a run (exports, reports) that can be
skipped while nothing they read has changed (``make demo``, docs/demo.md).

    python -m pipeline.stamp DIR                  # print the digest
    python -m pipeline.stamp DIR --check FILE     # exit 0 iff FILE holds the current digest
    python -m pipeline.stamp DIR --write FILE     # record it (after the steps succeeded)

The digest covers every stage's heads (unit, action key, ok/quarantined) and current outputs
(clip, blob digest): any run that changes an output, a cache key or a quarantine changes it;
a no-op run does not.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Sequence

from .errors import MotionpipeError


def state_digest(where: Path | str) -> str:
    """sha256 of the sorted heads and outputs of the workspace at ``where`` (folder or toml)."""
    from .workspace import Workspace

    ws = Workspace.open(where)
    manifest = ws.manifest(readonly=True)
    try:
        h = hashlib.sha256()
        for table, query in (("heads", "SELECT stage, unit, key, status FROM heads ORDER BY stage, unit"),
                             ("outputs", "SELECT stage, clip, digest FROM outputs ORDER BY stage, clip")):
            h.update(f"[{table}]\n".encode())
            for row in manifest.db.execute(query):
                h.update(("\x1f".join(row) + "\n").encode())
        return h.hexdigest()
    finally:
        manifest.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.stamp", description=__doc__.split("\n\n")[0])
    parser.add_argument("workspace", metavar="DIR")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", metavar="FILE", help="exit 0 if FILE holds the current digest, else 1")
    group.add_argument("--write", metavar="FILE", help="write the current digest to FILE")
    args = parser.parse_args(argv)
    try:
        digest = state_digest(args.workspace)
    except MotionpipeError as exc:
        print(f"stamp: {exc}", file=sys.stderr)
        return 2
    if args.check:
        path = Path(args.check)
        return 0 if path.is_file() and path.read_text(encoding="utf-8").strip() == digest else 1
    if args.write:
        Path(args.write).write_text(digest + "\n", encoding="utf-8")
        return 0
    print(digest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
