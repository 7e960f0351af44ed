"""The synthetic workspace's whole `all` DAG with its blobs and every source on a local S3 server
(moto, 127.0.0.1) against the same build on local disk, both with the process executor (2
workers): wall time of each, whether the state digests agree, and whether the HumanML3D exports
are byte-identical (docs/scale-out.md). About 6 minutes on 2 cores.

    .venv/bin/python bench/bench_s3_all.py build/s3-all      # the folder is emptied first
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from _s3 import local_s3, use_endpoint

REPO = Path(__file__).resolve().parent.parent
BUCKET = "allcheck"


def motionpipe(*args: str) -> subprocess.CompletedProcess:
    """``python -m pipeline ARGS``, printed with its exit code, wall time and first line."""
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=REPO, capture_output=True, text=True)
    first = out.stdout.strip().splitlines()[:1]
    print(" ".join(args[:4]), "->", out.returncode, f"{time.perf_counter() - start:.0f} s", first,
          out.stderr[-300:] if out.returncode else "", flush=True)
    return out


def state_digest(ws: Path) -> str:
    return subprocess.run([sys.executable, "-m", "pipeline.stamp", str(ws)], cwd=REPO, capture_output=True,
                          text=True).stdout.strip()


def export_digest(ws: Path) -> str:
    """sha256 over the relative paths and bytes of the workspace's HumanML3D export."""
    motionpipe("-C", str(ws), "export", "hml3d", "--out", str(ws / "HumanML3D"))
    h = hashlib.sha256()
    for path in sorted((ws / "HumanML3D").rglob("*")):
        if path.is_file():
            h.update(str(path.relative_to(ws)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "build/s3-all").resolve()
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    local, remote = root / "local", root / "remote"
    with local_s3() as port:
        fs = use_endpoint(f"http://127.0.0.1:{port}")
        fs.mkdir(BUCKET)
        motionpipe("init", str(local), "--synthetic")
        shutil.copytree(local, remote, ignore=shutil.ignore_patterns(".motionpipe", "raw"))
        fs.put(str(local / "raw") + "/", f"{BUCKET}/raw/", recursive=True)
        toml = remote / "pipeline.toml"
        text = re.sub(r'path = "raw/', f'path = "s3://{BUCKET}/raw/', toml.read_text())
        toml.write_text(text.replace("[store]\n", f'[store]\nblobs = "s3://{BUCKET}/store"\n', 1))
        for ws in (local, remote):
            motionpipe("-C", str(ws), "-q", "run", "--executor", "process", "--workers", "2")
        stamps = [state_digest(ws) for ws in (local, remote)]
        print("state digests equal:", stamps[0] == stamps[1], stamps)
        exports = [export_digest(ws) for ws in (local, remote)]
        print("hml3d exports identical:", exports[0] == exports[1], exports)


if __name__ == "__main__":
    main()
