"""Reproducibility: fresh builds and different executors give identical manifests and bytes."""

from __future__ import annotations

import hashlib


def blob_hashes(ws) -> dict[tuple[str, str], str]:
    """(stage, clip) -> sha256 of the bytes actually on disk."""
    return {k: hashlib.sha256(ws.blob(d).read_bytes()).hexdigest() for k, d in ws.outputs().items()}


def test_two_fresh_builds_are_identical(make_toy):
    a, b = make_toy("a"), make_toy("b")
    a.run()
    b.run()
    assert a.content() == b.content()
    assert blob_hashes(a) == blob_hashes(b)
    assert all(digest == d for (k, d), digest in zip(a.outputs().items(), blob_hashes(a).values()))


def test_serial_and_process_executors_agree(make_toy):
    serial, process = make_toy("serial"), make_toy("process")
    serial.run("--executor", "serial")
    process.run("--executor", "process", "--workers", "2", "--batch-size", "2")
    assert serial.content() == process.content()
    assert blob_hashes(serial) == blob_hashes(process)


def test_batch_size_does_not_change_results(make_toy):
    one, many = make_toy("one"), make_toy("many")
    one.run("--batch-size", "1")
    many.run("--batch-size", "64")
    assert one.content() == many.content()


def test_incremental_build_equals_fresh_build(make_toy):
    inc, fresh = make_toy("inc"), make_toy("fresh")
    inc.run()
    for ws in (inc, fresh):
        ws.write_clip("c2", "4 4 4 4")
        ws.set_params("[params.scale]\nfactor = 1.5")
    inc.run()
    fresh.run()
    assert inc.outputs() == fresh.outputs()


def test_demo_dag_rebuilds_byte_identically(tmp_path):
    import subprocess
    import sys

    from conftest import REPO

    digests = []
    for name in ("one", "two"):
        ws = tmp_path / name
        subprocess.run([sys.executable, "-m", "pipeline", "init", str(ws), "--demo"], check=True, cwd=REPO,
                       capture_output=True)
        subprocess.run([sys.executable, "-m", "pipeline", "-C", str(ws), "run", "--executor", "serial"],
                       check=True, cwd=REPO, capture_output=True)
        out = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(ws), "status", "--json"], check=True,
                             cwd=REPO, capture_output=True, text=True)
        import sqlite3

        with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as db:
            digests.append(sorted(db.execute("SELECT stage, clip, digest FROM outputs")))
        assert '"pack"' in out.stdout
    assert digests[0] == digests[1] and len(digests[0]) > 100
