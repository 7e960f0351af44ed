"""Bad input, crashes and concurrency: nothing lost, nothing half-written, nothing run twice at once."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

CLIPS = [f"c{i}" for i in range(6)]


def test_failing_clip_is_quarantined_and_the_run_goes_on(toy):
    toy.write_clip("c2", "-1 2 3 4")
    out = toy.run(check=False)
    assert out.returncode == 1
    assert "FAILED positive c2: ValueError: negative value -1.0" in out.stdout
    outputs = toy.outputs()
    assert ("positive", "c2") not in outputs
    assert all(("positive", c) in outputs for c in CLIPS if c != "c2")
    assert ("total", "*") in outputs  # other stages unaffected
    rows = json.loads(toy.cli("quarantine", "list", "--json").stdout)
    assert [(r["stage"], r["clip"], r["error_type"]) for r in rows] == [("positive", "c2", "ValueError")]
    shown = toy.cli("quarantine", "show", "c2")
    assert "negative value" in shown.stdout and "Traceback" in shown.stdout
    assert "values [c2]:" in shown.stdout  # the input digest is recorded


def test_quarantined_clip_is_not_retried_until_its_key_changes(toy):
    toy.write_clip("c2", "-1 2 3 4")
    toy.run(check=False)
    again = toy.run(check=False)
    assert again.returncode == 1  # still reported
    assert "still quarantined" in again.stdout
    assert toy.executed() == set()
    retried = toy.run("--retry-quarantined", check=False)
    assert ("positive", "c2") not in toy.outputs() and retried.returncode == 1
    toy.write_clip("c2", "1 2 3 4")
    fixed = toy.run()
    assert ("positive", "c2") in toy.executed()
    assert fixed.returncode == 0
    assert json.loads(toy.cli("quarantine", "list", "--json").stdout) == []


def test_fail_fast_stops_at_the_first_failure(toy):
    toy.write_clip("c3", "")
    out = toy.run("--fail-fast", "--batch-size", "1", check=False)
    assert out.returncode == 1
    assert "--fail-fast" in out.stdout
    # Serial order is clip order: c0..c2 ran, c3 failed, nothing after it (nor later stages).
    assert toy.executed() == {("parse", "c0"), ("parse", "c1"), ("parse", "c2")}


def test_bad_source_blocks_downstream_without_losing_other_clips(toy):
    toy.write_clip("c1", "not numbers")
    toy.run(check=False)
    outputs = toy.outputs()
    assert ("parse", "c1") not in outputs and ("scale", "c1") not in outputs
    assert all(("scale", c) in outputs for c in CLIPS if c != "c1")
    plan = {(r["stage"], r["clip"]): r for r in toy.plan()}
    assert plan[("scale", "c1")]["state"] == "blocked"


def test_missing_join_input_is_quarantined_with_a_reason(toy):
    (toy.root / "meta" / "c3.json").unlink()
    toy.run(check=False)
    rows = json.loads(toy.cli("quarantine", "list", "--json").stdout)
    assert [(r["stage"], r["clip"], r["error_type"]) for r in rows] == [("labelled", "c3", "MissingInput")]
    assert "meta has no clip 'c3'" in rows[0]["message"]
    toy.write_meta("c3", "back")
    toy.run()
    assert ("labelled", "c3") in toy.outputs()


def test_worker_that_dies_quarantines_only_its_clip(toy):
    toy.set_params('[params.parse]\ncrash_on = "c4"')
    out = toy.run("--executor", "process", "--workers", "2", check=False)
    assert out.returncode == 1
    rows = json.loads(toy.cli("quarantine", "list", "--json").stdout)
    assert [(r["stage"], r["clip"], r["error_type"]) for r in rows] == [("parse", "c4", "WorkerLost")]
    assert all(("parse", c) in toy.outputs() for c in CLIPS if c != "c4")


def test_flipped_byte_is_detected_by_verify(toy):
    toy.run()
    assert toy.cli("verify").returncode == 0
    digest = toy.outputs()[("scale", "c1")]
    path = toy.blob(digest)
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    os.chmod(path, 0o644)
    path.write_bytes(bytes(data))
    out = toy.cli("verify", check=False)
    assert out.returncode == 1
    assert f"CORRUPT {path}" in out.stdout and "scale:c1" in out.stdout
    toy.cli("verify", "--repair", check=False)
    toy.run()
    assert ("scale", "c1") in toy.executed()
    assert toy.cli("verify").returncode == 0


def test_concurrent_run_is_refused_naming_the_holder(toy):
    toy.set_params("[params.parse]\nsleep_s = 0.3")
    first = toy.popen("run")
    lock = toy.root / ".motionpipe" / "lock"
    deadline = time.time() + 30
    while time.time() < deadline and not (lock.exists() and lock.read_text()):
        time.sleep(0.05)
    second = toy.run(check=False)
    assert second.returncode == 3
    assert f"pid {first.pid}" in second.stderr and "--wait" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    waited = toy.run("--wait")
    assert first.wait(timeout=60) == 0
    assert waited.returncode == 0


def _children(pid: int) -> list[int]:
    found = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            found += [int(c) for c in f.read().split()]
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


KILL_POINTS = ["after_scan", "after_blob_write:7", "before_commit:3", "after_commit:5", "after_commit:20"]


@pytest.mark.parametrize("point", KILL_POINTS)
def test_sigkill_then_resume(make_toy, point):
    reference = make_toy("reference")
    reference.run()
    toy = make_toy("killed")
    killed = toy.run(env={"MOTIONPIPE_FAULT": point}, check=False)
    assert killed.returncode == -signal.SIGKILL
    toy.run()
    assert toy.cli("verify").returncode == 0
    assert toy.outputs() == reference.outputs()
    assert toy.content() == reference.content()
    with toy.db() as db:
        statuses = [s for (s,) in db.execute("SELECT status FROM runs ORDER BY run_id")]
    assert statuses == ["interrupted", "ok"]
    assert not list((toy.root / ".motionpipe" / "tmp").iterdir())


@pytest.mark.parametrize("delay", [0.4, 1.2, 2.5])
def test_external_sigkill_of_a_process_executor_run(make_toy, delay):
    reference = make_toy("reference")
    reference.run()
    toy = make_toy("killed")
    toy.set_params("[params.parse]\nsleep_s = 0.25")
    proc = toy.popen("run", "--executor", "process", "--workers", "2", "--batch-size", "1")
    time.sleep(delay)
    children = _children(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 10  # orphaned workers notice and exit by themselves
    while time.time() < deadline and any(os.path.exists(f"/proc/{c}") and _alive(c) for c in children):
        time.sleep(0.1)
    assert not [c for c in children if os.path.exists(f"/proc/{c}") and _alive(c)]
    toy.edit("pipeline.toml", "sleep_s = 0.25", "sleep_s = 0.0")
    toy.run("--wait")
    assert toy.cli("verify").returncode == 0
    assert toy.outputs() == reference.outputs()


def test_process_workers_run_one_thread_each(toy):
    toy.run("--dag", "toydags:probe_dag", "--executor", "process", "--workers", "2")
    import json as _json

    from pipeline.codec import decode

    reports = [decode(toy.blob(d).read_bytes()) for (s, _), d in toy.outputs().items() if s == "threads"]
    assert len(reports) == 6
    assert all(r == {"omp": "1", "mkl": "1", "torch": 1, "pid": 0} for r in reports), _json.dumps(reports)


def test_serial_runs_are_pinned_to_one_thread_too(toy):
    toy.run("--dag", "toydags:probe_dag", "--executor", "serial")
    from pipeline.codec import decode

    reports = [decode(toy.blob(d).read_bytes()) for (s, _), d in toy.outputs().items() if s == "threads"]
    assert reports and all(r["omp"] == "1" and r["torch"] == 1 for r in reports)


@pytest.mark.parametrize("batch", ["1", "64"])
def test_expand_children_clashing_across_parents_are_refused(toy, batch):
    out = toy.run("--dag", "toydags:collide_dag", "--batch-size", batch, check=False)
    assert out.returncode == 1
    rows = json.loads(toy.cli("quarantine", "list", "--json").stdout)
    assert len(rows) == 11 and {r["error_type"] for r in rows} == {"DuplicateClip"}
    outputs = toy.outputs()
    assert [c for s, c in outputs if s == "collide"] == ["shared"]
