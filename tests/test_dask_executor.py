"""The Dask executor: parity with serial/process runs, worker loss, stage failures, resumption."""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import REPO, manifest_content

pytest.importorskip("distributed")

KILLER_STAGES = '''
"""Test stages: ``square`` kills its own worker process on the victim clip, the first time only."""

import os
from dataclasses import dataclass

from pipeline import Dag, Input, Json, Schema, Source, stage

OUT = Schema(name="killer_out", version="1", body=Json())


@dataclass(frozen=True)
class SquareParams:
    marker: str = ""
    victim: str = "c5"


@stage(name="square", version="1", inputs={"raw": Input("raw")}, params=SquareParams, output=OUT)
def square(raw, params, clip_id):
    value = float(raw.read_bytes())
    if clip_id == params.victim and params.marker and not os.path.exists(params.marker):
        open(params.marker, "w").close()
        os.kill(os.getpid(), 9)  # mid-task: earlier clips of this batch already wrote their blobs
    return {"clip": clip_id, "square": value * value, "omp": os.environ.get("OMP_NUM_THREADS")}


@stage(name="total", version="1", inputs={"squares": Input("square")}, granularity="global", output=OUT)
def total(squares):
    return {"sum": sum(v["square"] for v in squares.values()), "n": len(squares),
            "omp": sorted({v["omp"] for v in squares.values()})}


dag = Dag("killer", sources=[Source("raw", pattern="*.txt")], stages=[square, total])
'''


def cli(ws: Path, *args: str, check: bool = True, timeout: float = 180) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(ws), *args], capture_output=True, text=True,
                         cwd=REPO, timeout=timeout)
    if check and out.returncode != 0:
        raise AssertionError(f"motionpipe {' '.join(args)} exited {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


def set_executor(ws: Path, **keys: object) -> None:
    """Add keys to the workspace's [executor] table."""
    toml = ws / "pipeline.toml"
    lines = "".join(f"{k} = {json.dumps(v)}\n" for k, v in keys.items())
    text = toml.read_text()
    assert "[executor]\n" in text
    toml.write_text(text.replace("[executor]\n", "[executor]\n" + lines, 1))


def output_bytes(ws: Path, stage: str | None = None) -> dict[tuple[str, str], str]:
    """(stage, clip) -> sha256 of the blob bytes on disk."""
    with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as db:
        rows = db.execute("SELECT stage, clip, digest FROM outputs").fetchall()
    cas = ws / ".motionpipe" / "cas"
    return {(s, c): hashlib.sha256((cas / d[:2] / d).read_bytes()).hexdigest()
            for s, c, d in rows if stage is None or s == stage}


@pytest.fixture(scope="module")
def demo_template(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("demo") / "template"
    subprocess.run([sys.executable, "-m", "pipeline", "init", str(root), "--demo"], check=True, cwd=REPO,
                   capture_output=True)
    return root


def test_serial_process_and_dask_give_identical_manifests_and_shards(demo_template, tmp_path):
    runs = {"serial": ("serial", 1, {}), "process-1": ("process", 1, {}), "process-2": ("process", 2, {}),
            "dask-threads-1": ("dask", 1, {"processes": False}), "dask-threads-2": ("dask", 2, {"processes": False}),
            "dask-processes-2": ("dask", 2, {"processes": True})}
    results = {}
    for name, (kind, workers, extra) in runs.items():
        ws = tmp_path / name
        shutil.copytree(demo_template, ws)
        if extra:
            set_executor(ws, **extra)
        cli(ws, "-q", "run", "--executor", kind, "--workers", str(workers), "--batch-size", "3")
        results[name] = (manifest_content(ws), output_bytes(ws))
        with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as db:
            assert db.execute("SELECT executor FROM runs").fetchall() == [(kind,)]
    ref_content, ref_bytes = results["serial"]
    assert len(ref_content["actions"]) > 100
    assert any(stage == "pack" for stage, _ in ref_bytes)  # the shards of the demo DAG
    for name, (got_content, got_bytes) in results.items():
        assert got_content == ref_content, name
        assert got_bytes == ref_bytes, name


def _killer_workspace(root: Path, n: int = 8, marker: Path | None = None) -> Path:
    (root / "code").mkdir(parents=True)
    (root / "code" / "killer_stages.py").write_text(KILLER_STAGES)
    (root / "raw").mkdir()
    for i in range(n):
        (root / "raw" / f"c{i}.txt").write_text(f"{i}\n")
    (root / "pipeline.toml").write_text(textwrap.dedent(f"""\
        [store]
        path = ".motionpipe"
        [executor]
        kind = "dask"
        workers = 2
        batch_size = 2
        [run]
        dag = "killer_stages:dag"
        [engine]
        python_path = ["code"]
        [sources.raw]
        path = "raw"
        [params.square]
        marker = "{marker or ''}"
        """))
    return root


def test_killed_worker_is_replaced_and_each_unit_is_recorded_once(tmp_path):
    marker = tmp_path / "killed-once"
    ws = _killer_workspace(tmp_path / "ws", marker=marker)
    out = cli(ws, "-q", "run", "--executor", "dask")
    assert marker.exists(), "the victim never ran: the test tested nothing"
    assert "run 1: 9 executed" in out.stdout
    with sqlite3.connect(ws / ".motionpipe" / "manifest.sqlite") as db:
        actions = db.execute("SELECT stage, unit FROM actions").fetchall()
        heads = db.execute("SELECT stage, unit, status FROM heads").fetchall()
        total_digest = db.execute("SELECT digest FROM outputs WHERE stage='total'").fetchone()[0]
    assert sorted(actions) == sorted(set(actions)) and len(actions) == 9
    assert sorted(heads) == sorted([("square", f"c{i}", "ok") for i in range(8)] + [("total", "*", "ok")])
    total = json.loads((ws / ".motionpipe" / "cas" / total_digest[:2] / total_digest).read_bytes())
    assert total == {"n": 8, "sum": float(sum(i * i for i in range(8))), "omp": ["1"]}  # pinned on workers
    verify = cli(ws, "verify")
    assert "all OK" in verify.stdout
    # The same keys and bytes as a run in which no worker died.
    ref = _killer_workspace(tmp_path / "ref", marker=marker)
    cli(ref, "-q", "run", "--executor", "serial")
    assert manifest_content(ref) == manifest_content(ws)


def test_stage_exception_on_a_dask_worker_is_quarantined_as_locally(toy, make_toy):
    local = make_toy("local")
    for ws in (toy, local):
        ws.write_clip("c2", "-1 2 3 4")
    set_executor(toy.root, processes=False)
    out = toy.run("--executor", "dask", "--workers", "2", check=False)
    local.run("--executor", "serial", check=False)
    assert out.returncode == 1
    assert "FAILED positive c2: ValueError: negative value -1.0" in out.stdout
    rows = json.loads(toy.cli("quarantine", "list", "--json").stdout)
    assert [(r["stage"], r["clip"], r["error_type"]) for r in rows] == [("positive", "c2", "ValueError")]
    assert rows == json.loads(local.cli("quarantine", "list", "--json").stdout)
    strip = lambda c: {k: v for k, v in c.items() if k != "quarantine"}  # noqa: E731 (tracebacks name paths)
    assert strip(toy.content()) == strip(local.content())


def test_coordinator_killed_during_a_dask_run_resumes(toy, make_toy):
    set_executor(toy.root, processes=True)
    killed = toy.run("--executor", "dask", "--workers", "2", "--batch-size", "1", check=False,
                     env={"MOTIONPIPE_FAULT": "after_commit:3"})
    assert killed.returncode == -9, killed.stderr
    with toy.db() as db:
        assert db.execute("SELECT COUNT(*) FROM actions").fetchone()[0] >= 3
    toy.run("--executor", "serial")  # resumes from what was committed (orphaned workers exited)
    clean = make_toy("clean")
    clean.run()
    assert toy.content() == clean.content()
    assert "all OK" in toy.cli("verify").stdout


def flaky(marker: str) -> str:
    """Raises the first time (as a storage hiccup would), succeeds when retried."""
    if not Path(marker).exists():
        Path(marker).touch()
        raise OSError("transient")
    return "ok"


def test_dask_executor_connects_to_an_existing_cluster(tmp_path, monkeypatch):
    from distributed import LocalCluster

    from pipeline import dask_executor
    from pipeline.dask_executor import DaskExecutor
    from pipeline.errors import MotionpipeError

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                      scheduler_port=0) as cluster:
        ex = DaskExecutor(1, address=cluster.scheduler_address, python_path=[str(tmp_path)])
        try:
            assert ex.workers == 2  # from the cluster, not the configured count
            assert [f.result(timeout=30) for f in [ex.submit(pow, 2, k) for k in range(4)]] == [1, 2, 4, 8]
            retried = ex.submit(flaky, str(tmp_path / "flaky"))
            assert retried.result(timeout=30) == "ok" and (tmp_path / "flaky").exists()
            failed = ex.submit(int, "x")
            with pytest.raises(ValueError):
                failed.result(timeout=30)
            import sys as remote_sys  # threads: the plugin ran in this process

            assert str(tmp_path) in remote_sys.path
        finally:
            ex.shutdown()
        assert len(cluster.scheduler.workers) == 2  # shutting down the executor leaves the cluster alone
        # A worker with other library versions would store bytes under keys that do not describe them.
        real = dask_executor._worker_environment

        def older_numpy(libraries):
            env = real(libraries)
            return {**env, "libraries": {**env["libraries"], "numpy": "1.0.0"}}

        monkeypatch.setattr(dask_executor, "_worker_environment", older_numpy)
        with pytest.raises(MotionpipeError, match=r"environment differs from the coordinator's \(numpy 1.0.0 vs"):
            DaskExecutor(1, address=cluster.scheduler_address)


def test_unreachable_scheduler_is_a_clear_error(toy):
    set_executor(toy.root, address="tcp://127.0.0.1:9")
    out = toy.run("--executor", "dask", check=False, env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"})
    assert out.returncode == 2
    assert "pipeline.toml: executor.address: cannot reach the Dask scheduler 'tcp://127.0.0.1:9'" in out.stderr
    toml = toy.root / "pipeline.toml"
    toml.write_text(toml.read_text().replace('"tcp://127.0.0.1:9"', '"http://127.0.0.1:9"'))
    out = toy.run("--executor", "dask", check=False)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "pipeline.toml: executor.address: unknown address scheme 'http'" in out.stderr


def test_a_failure_while_starting_closes_the_local_cluster(monkeypatch):
    from pipeline import dask_executor

    closed = []

    class Recording(dask_executor.LocalCluster):
        def close(self, *args, **kwargs):
            closed.append(self)
            return super().close(*args, **kwargs)

    def broken_setup(self, *args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C while the cluster starts

    monkeypatch.setattr(dask_executor, "LocalCluster", Recording)
    monkeypatch.setattr(dask_executor.MotionpipeWorkerPlugin, "__init__", broken_setup)
    with pytest.raises(KeyboardInterrupt):
        dask_executor.DaskExecutor(1, processes=False)
    assert len(closed) == 1 and closed[0].status.name == "closed"


class _Deaf:
    """An ``as_completed`` stand-in that never reports anything (the hang of a lost completion)."""

    def add(self, task) -> None:
        self.last = task

    def has_ready(self) -> bool:
        return False


def _boom() -> None:
    raise RuntimeError("worker side failure")


def _die() -> None:
    import os

    os._exit(3)


def test_a_completion_as_completed_never_reports_still_resolves(monkeypatch):
    import time

    from pipeline import dask_executor as dx

    monkeypatch.setattr(dx, "WATCHDOG_S", 0.2)
    ex = dx.DaskExecutor(workers=1, processes=False)
    try:
        ex._done = _Deaf()
        ok, bad = ex.submit(sum, [1, 2, 3]), ex.submit(_boom)
        start = time.monotonic()
        assert ok.result(timeout=30) == 6
        with pytest.raises(RuntimeError, match="worker side failure"):
            bad.result(timeout=30)
        assert time.monotonic() - start < 30 and not ex._pending
    finally:
        ex.shutdown()


def test_a_task_whose_worker_keeps_dying_ends_as_killed_worker_in_bounded_time():
    import time

    import dask
    from distributed import KilledWorker

    from pipeline.dask_executor import DaskExecutor

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        ex = DaskExecutor(workers=1, processes=True)
        try:
            start = time.monotonic()
            future = ex.submit(_die)
            with pytest.raises(KilledWorker):
                future.result(timeout=120)
            assert time.monotonic() - start < 120
        finally:
            ex.shutdown()


def _where() -> str:
    from distributed import get_worker

    return get_worker().address


def test_a_worker_joining_late_with_another_environment_is_refused_before_it_works(monkeypatch):
    import time

    from distributed import LocalCluster

    from pipeline import dask_executor

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                      scheduler_port=0) as cluster:
        ex = dask_executor.DaskExecutor(1, address=cluster.scheduler_address)
        try:
            first = set(cluster.scheduler.workers)
            real = dask_executor._worker_environment

            def older_numpy(libraries):  # what a worker with another install reports
                env = real(libraries)
                return {**env, "libraries": {**env["libraries"], "numpy": "1.0.0"}}

            monkeypatch.setattr(dask_executor, "_worker_environment", older_numpy)
            cluster.scale(2)  # a worker joins after the coordinator's check
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and len(cluster.workers) < 2:
                time.sleep(0.05)
            time.sleep(1.0)
            ran_on = {f.result(timeout=30) for f in [ex.submit(_where) for _ in range(8)]}
            assert ran_on <= first  # no task ran on the late worker
            late = [w for w in cluster.workers.values() if w.address not in first]
            assert late and all(getattr(w, "_motionpipe_refused", "").startswith("numpy 1.0.0 vs") for w in late)
            assert set(cluster.scheduler.workers) == first  # the refused worker left the cluster
        finally:
            ex.shutdown()


def _start(*args: str, code: Path) -> subprocess.Popen:
    """A ``dask scheduler`` / ``dask worker`` process that can import the workspace's stage code
    (the scheduler unpickles task graphs too)."""
    import os

    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(code)}, cwd=REPO)


def _wait_for_port(port: int, timeout: float = 60) -> None:
    import socket
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


def test_the_scheduler_killed_mid_run_stops_cleanly_and_the_next_run_resumes(toy, make_toy):
    """An external scheduler is SIGKILLed while clips are in flight: the run stops with a clear
    message, no clip is quarantined as if its inputs were bad, and a run on a new scheduler resumes
    without --retry-quarantined and reaches the digests of a run that never failed."""
    import socket
    import time

    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                    "--no-dashboard", code=toy.root / "code")]
    try:
        _wait_for_port(port)
        procs.append(_start("distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard",
                            code=toy.root / "code"))
        set_executor(toy.root, address=address)
        toy.set_params("[params.parse]\nsleep_s = 0.5")
        run = toy.popen("run", "--executor", "dask",
                        env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"})
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list((toy.root / ".motionpipe" / "cas").rglob("*")):
            time.sleep(0.05)  # until the first blob: clips are in flight
        procs[0].kill()
        out, err = run.communicate(timeout=180)
        assert run.returncode != 0 and time.monotonic() < deadline + 180
        log = out + err
        assert "error: the Dask scheduler is lost" in log and "nothing is quarantined for it" in log, log
        assert "no quarantined clips" in toy.cli("quarantine", "list").stdout, log
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=30)
    again = toy.run("--executor", "serial")  # a fresh executor: the rest of the work, nothing retried
    assert "executed" in again.stdout and "quarantined" not in again.stdout
    ref = make_toy("reference")
    ref.set_params("[params.parse]\nsleep_s = 0.5")
    ref.run("--executor", "serial")
    assert toy.content() == ref.content()
