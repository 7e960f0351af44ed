"""Blobs and sources on a real S3-protocol server: moto's server mode on 127.0.0.1, as s3fs's own
tests run it. No credentials come from the environment (the fixture sets throw-away ones)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, manifest_content

moto_server = pytest.importorskip("moto.server")
s3fs = pytest.importorskip("s3fs")
import fsspec  # noqa: E402

BUCKET = "motionpipe-test"


@pytest.fixture(scope="module")
def s3_server():
    """A moto S3 server on a free 127.0.0.1 port, for the whole module."""
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    yield f"http://{host}:{port}"
    server.stop()


@pytest.fixture
def s3(s3_server, monkeypatch, tmp_path):
    """Point fsspec's s3 (here and in worker processes) at the server, with dummy credentials and
    no config files or instance metadata from this machine; a fresh prefix per test."""
    env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_SESSION_TOKEN": "testing",
           "AWS_DEFAULT_REGION": "us-east-1", "AWS_EC2_METADATA_DISABLED": "true",
           "AWS_CONFIG_FILE": str(tmp_path / "no-aws-config"), "AWS_SHARED_CREDENTIALS_FILE": str(tmp_path / "none"),
           "FSSPEC_S3_ENDPOINT_URL": s3_server, "FSSPEC_S3_KEY": "testing", "FSSPEC_S3_SECRET": "testing",
           "MOTIONPIPE_SOURCE_CACHE": str(tmp_path / "source-cache")}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setitem(fsspec.config.conf, "s3", {"endpoint_url": s3_server, "key": "testing", "secret": "testing"})
    fs = fsspec.filesystem("s3", skip_instance_cache=True)
    if not fs.exists(BUCKET):
        fs.mkdir(BUCKET)
    prefix = f"{BUCKET}/{tmp_path.name}"
    yield fs, f"s3://{prefix}"
    fs.rm(prefix, recursive=True) if fs.exists(prefix) else None


def _init_demo(root: Path) -> Path:
    subprocess.run([sys.executable, "-m", "pipeline", "init", str(root), "--demo"], check=True, cwd=REPO,
                   capture_output=True)
    return root


def _on_s3(root: Path, fs, url: str, sources: bool = True) -> Path:
    """The demo workspace at ``root`` with its blobs (and raw clips) under ``url``."""
    _init_demo(root)
    toml = root / "pipeline.toml"
    text = toml.read_text().replace("[store]\n", f'[store]\nblobs = "{url}/store"\n', 1)
    if sources:
        fs.put(str(root / "raw" / "demo") + "/", url[len("s3://"):] + "/raw/", recursive=True)
        text = text.replace('path = "raw/demo"', f'path = "{url}/raw"')
        shutil.rmtree(root / "raw")  # nothing local is read
    toml.write_text(text)
    return root


def mp(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(root), *args], capture_output=True, text=True,
                         cwd=REPO)
    if check and out.returncode != 0:
        raise AssertionError(f"motionpipe {' '.join(args)} exited {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


def _state(root: Path) -> str:
    return subprocess.run([sys.executable, "-m", "pipeline.stamp", str(root)], capture_output=True, text=True,
                          cwd=REPO, check=True).stdout.strip()


@pytest.mark.parametrize("executor", ["serial", "process", "dask"])
def test_a_workspace_on_s3_matches_a_local_build(s3, tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    fs, url = s3
    local = _init_demo(tmp_path / "local")
    mp(local, "-q", "run", "--executor", "serial")
    remote = _on_s3(tmp_path / "remote", fs, url)
    out = mp(remote, "-q", "run", "--executor", executor, "--workers", "2")
    assert "151 executed" in out.stdout
    assert manifest_content(remote) == manifest_content(local)  # same keys, lineage and digests
    assert _state(remote) == _state(local)
    stored = {k.rsplit("/", 1)[-1] for k in fs.find(f"{url[5:]}/store/cas")}
    local_blobs = {p.name for p in (local / ".motionpipe" / "cas").rglob("*") if p.is_file()}
    assert stored == local_blobs
    digest = sorted(stored)[0]
    assert fs.cat_file(f"{url[5:]}/store/cas/{digest[:2]}/{digest}") == \
        (local / ".motionpipe" / "cas" / digest[:2] / digest).read_bytes()
    assert not (remote / ".motionpipe" / "cas").exists()  # only the manifest and the lock are local
    assert "no-op" in mp(remote, "run").stdout  # a rescan is one listing of the bucket


def test_verify_finds_a_flipped_object_and_gc_spares_what_another_workspace_uses(s3, tmp_path):
    fs, url = s3
    a = _on_s3(tmp_path / "a", fs, url, sources=False)
    mp(a, "-q", "run")
    assert "all OK" in mp(a, "verify").stdout
    # A second workspace on the same bucket with other parameters: blobs of its own.
    b = _on_s3(tmp_path / "b", fs, url, sources=False)
    with (b / "pipeline.toml").open("a") as toml:
        toml.write("\n[params.center]\nroot_joint = 1\n")
    mp(b, "-q", "run")
    b_digests = set(_referenced(b))
    a_digests = set(_referenced(a))
    assert b_digests - a_digests, "the second workspace made no blobs of its own: the test tests nothing"
    # gc of the first workspace keeps everything the second one references.
    gc = mp(a, "gc", "--grace", "0").stdout
    assert gc.startswith("removed 0 unreferenced blobs")
    stored = {k.rsplit("/", 1)[-1] for k in fs.find(f"{url[5:]}/store/cas")}
    assert a_digests | b_digests <= stored
    assert "all OK" in mp(b, "verify").stdout
    # A blob nobody references goes; a young one stays while others share the store (the grace).
    junk = b"unreferenced"
    junk_digest = hashlib.sha256(junk).hexdigest()
    fs.pipe_file(f"{url[5:]}/store/cas/{junk_digest[:2]}/{junk_digest}", junk)
    assert mp(a, "gc").stdout.startswith("removed 0 ")
    assert mp(a, "gc", "--grace", "0").stdout.startswith(f"removed 1 unreferenced blobs ({len(junk)} bytes)")
    # A flipped object is found and named.
    victim = sorted(a_digests)[0]
    fs.pipe_file(f"{url[5:]}/store/cas/{victim[:2]}/{victim}", b"flipped bytes")
    out = mp(a, "verify", check=False)
    assert out.returncode != 0 and "CORRUPT" in out.stdout + out.stderr and victim in out.stdout + out.stderr


def _referenced(root: Path) -> list[str]:
    import sqlite3

    with sqlite3.connect(root / ".motionpipe" / "manifest.sqlite") as db:
        return [d for (d,) in db.execute("SELECT digest FROM outputs")]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_s3_server_stopping_mid_run_quarantines_nothing_and_the_next_run_completes(s3, toy, make_toy,
                                                                                       monkeypatch):
    """The bucket's server goes away during a run, then comes back: the run stops cleanly (after the
    backend's own retries; docs/scale-out.md), records no blob it did not finish, quarantines no clip,
    and the next run, without --retry-quarantined, reaches the digests of a run that never failed."""
    import threading
    import time

    fs, _ = s3
    port = _free_port()
    endpoint = f"http://127.0.0.1:{port}"
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    env = {"FSSPEC_S3_ENDPOINT_URL": endpoint, "AWS_MAX_ATTEMPTS": "2", "AWS_RETRY_MODE": "standard"}
    monkeypatch.setitem(fsspec.config.conf, "s3", {"endpoint_url": endpoint, "key": "testing", "secret": "testing"})
    own = fsspec.filesystem("s3", skip_instance_cache=True)
    if not own.exists(BUCKET):
        own.mkdir(BUCKET)
    url = f"s3://{BUCKET}/restart-{port}"
    toy.edit("pipeline.toml", "[store]\n", f'[store]\nblobs = "{url}"\n')
    toy.set_params("[params.parse]\nsleep_s = 0.4")
    def stop_after_the_first_blob() -> None:  # mid-run: parse takes 6 x 0.4 s
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not own.find(f"{url[5:]}/cas"):
            own.invalidate_cache()
            time.sleep(0.05)
        server.stop()

    stopper = threading.Thread(target=stop_after_the_first_blob)
    stopper.start()
    try:
        started = time.monotonic()
        down = toy.cli("run", check=False, env=env, timeout=300)
        stopper.join()
        assert down.returncode == 1 and time.monotonic() - started < 300
        log = down.stdout + down.stderr
        assert "blob store failed" in log and "nothing was quarantined" in log, log
        assert "no quarantined clips" in toy.cli("quarantine", "list", env=env).stdout
        server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
        server.start()
        again = toy.cli("run", env=env, timeout=300)
        assert "executed" in again.stdout and "quarantined" not in again.stdout
        assert "all OK" in toy.cli("verify", env=env).stdout  # no partial or missing blob is referenced
    finally:
        server.stop()
    ref = make_toy("reference")
    ref.set_params("[params.parse]\nsleep_s = 0.4")  # the same keys: only the store differs
    ref.cli("run")
    assert toy.content() == ref.content()


def test_a_slow_link_to_the_s3_server_still_gives_the_same_build(s3, s3_server, toy, make_toy, monkeypatch):
    """30 ms added to every request (a local delaying proxy; bench_dask.py measures 20 and 100 ms):
    the run completes, with the same digests."""
    from latency_proxy import LatencyProxy

    proxy = LatencyProxy(int(s3_server.rsplit(":", 1)[1]), 0.03)
    endpoint = f"http://127.0.0.1:{proxy.start()}"
    try:
        env = {"FSSPEC_S3_ENDPOINT_URL": endpoint}
        toy.edit("pipeline.toml", "[store]\n", f'[store]\nblobs = "s3://{BUCKET}/slow-{proxy.port}"\n')
        out = toy.cli("run", env=env, timeout=600)
        assert "executed" in out.stdout and "failed" not in out.stdout
        assert proxy.requests > 50  # the traffic really went through the delay
    finally:
        proxy.stop()
    ref = make_toy("reference")
    ref.cli("run")
    assert toy.content() == ref.content()


def _synthetic_on_s3(root: Path, template: Path, fs, url: str) -> Path:
    """A copy of the synthetic workspace ``template`` whose every source folder and blobs are on S3."""
    import re

    shutil.copytree(template, root, ignore=shutil.ignore_patterns(".motionpipe", "raw"))
    fs.put(str(template / "raw") + "/", url[len("s3://"):] + "/raw/", recursive=True)
    toml = root / "pipeline.toml"
    text = re.sub(r'path = "raw/', f'path = "{url}/raw/', toml.read_text())
    toml.write_text(text.replace("[store]\n", f'[store]\nblobs = "{url}/store"\n', 1))
    return root


@pytest.mark.slow
def test_the_synthetic_workspace_on_s3_builds_and_exports_as_a_local_one(s3, tmp_path):
    """`init --synthetic` (every source), its `sources` DAG on S3 blobs and S3 sources with Dask
    worker processes: the same state digest as the local build, and a byte-identical export."""
    pytest.importorskip("distributed")
    fs, url = s3
    local = tmp_path / "local"
    subprocess.run([sys.executable, "-m", "pipeline", "init", str(local), "--synthetic"], check=True, cwd=REPO,
                   capture_output=True)
    remote = _synthetic_on_s3(tmp_path / "remote", local, fs, url)
    mp(local, "-q", "run", "--dag", "sources", "--executor", "serial")
    mp(remote, "-q", "run", "--dag", "sources", "--executor", "dask", "--workers", "2")
    assert manifest_content(remote) == manifest_content(local)
    assert _state(remote) == _state(local)
    exports = []
    for root in (local, remote):
        out = root / "actor_humanact12.pkl"
        mp(root, "export", "actor-pkl", "--view", "actor_humanact12", "--out", str(out))
        exports.append(out.read_bytes())
    assert exports[0] == exports[1] and len(exports[0]) > 1000
