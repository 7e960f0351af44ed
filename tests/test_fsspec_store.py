"""Blob stores and source roots behind fsspec URLs (``memory://`` here; ``s3://`` & co. for users)."""

from __future__ import annotations

import hashlib
import secrets
import shutil
import subprocess
import sys
from pathlib import Path

import fsspec
import pytest

from conftest import REPO
from pipeline.cas import BlobStore
from pipeline.config import load_config
from pipeline.errors import ConfigError, SourceError
from pipeline.storage import FsspecBlobStore, is_url, open_blob_store


@pytest.fixture(autouse=True)
def source_cache(tmp_path, monkeypatch):
    """Remote source files are fetched into a per-test cache, not the shared temp folder."""
    monkeypatch.setenv("MOTIONPIPE_SOURCE_CACHE", str(tmp_path / "source-cache"))


@pytest.fixture
def memory_url() -> str:
    """A fresh ``memory://`` folder (the memory filesystem is process-wide)."""
    name = f"mp-test-{secrets.token_hex(6)}"
    yield f"memory://{name}"
    fs = fsspec.filesystem("memory")
    if fs.exists(f"/{name}"):
        fs.rm(f"/{name}", recursive=True)


def test_locations_open_the_right_store(tmp_path, memory_url):
    assert isinstance(open_blob_store(str(tmp_path)), BlobStore)
    local = open_blob_store(f"file://{tmp_path}")
    assert isinstance(local, BlobStore) and local.root == tmp_path and local.location == str(tmp_path)
    remote = open_blob_store(memory_url)
    assert isinstance(remote, FsspecBlobStore) and remote.location == memory_url
    assert is_url("s3://bucket/x") and is_url("simplecache::s3://b/x") and not is_url("/data/x")


@pytest.mark.parametrize("atomic_put", [True, False], ids=["conditional-put", "temp-then-mv"])
def test_fsspec_store_round_trip(memory_url, atomic_put):
    store = FsspecBlobStore(memory_url, atomic_put=atomic_put)
    store.ensure()
    sig0 = store.signature()
    d1 = store.put(b"hello")
    assert d1 == hashlib.sha256(b"hello").hexdigest()
    assert store.put(b"hello") == d1  # idempotent: a retried task writes the same key
    d2 = store.put(b"world" * 1000)
    assert store.get(d1) == b"hello" and store.exists(d2) and not store.exists("0" * 64)
    assert store.digests() == sorted([d1, d2]) and store.digest_set() == {d1, d2}
    assert str(store.path(d1)) == f"{memory_url}/cas/{d1[:2]}/{d1}"
    assert store.path(d2).stat().st_size == 5000
    assert store.signature() not in (sig0, FsspecBlobStore(memory_url).signature() + "x")
    assert store._listing(store.tmp) == []  # nothing left behind by a publish
    assert store.verify(d1) is None
    with pytest.raises(FileNotFoundError, match=f"blob {'0' * 64} is missing"):
        store.get("0" * 64)
    store.fs.pipe_file(store._key(d2), b"corrupt")
    assert store.verify(d2) == hashlib.sha256(b"corrupt").hexdigest()
    assert store.delete(d2) == len(b"corrupt") and store.delete(d2) == 0
    store.fs.pipe_file(f"{store.tmp}/leftover.123", b"partial")  # a killed writer's temp key
    assert store.clear_tmp() == 1 and store.digests() == [d1]


def test_a_missing_or_unknown_backend_is_a_clear_error(tmp_path):
    from pipeline.dag import Source
    from pipeline.scan import scan_source

    with pytest.raises(ConfigError, match=r"store.blobs 'nosuchproto://b/x': cannot open it: .*nosuchproto"):
        open_blob_store("nosuchproto://b/x")
    with pytest.raises(SourceError, match=r"source 'nosuchproto://b/raw': cannot open it"):
        scan_source(Source("raw", pattern="*"), "nosuchproto://b/raw", {})


def test_a_cached_local_store_survives_its_folders_being_removed(tmp_path):
    """Workers of a long-lived cluster keep their store object between runs (``worker.open_store``)."""
    store = BlobStore(tmp_path / "store")
    store.ensure()
    digest = store.put(b"first")
    shutil.rmtree(tmp_path / "store")  # e.g. the user wiped .motionpipe between two runs
    assert store.put(b"first") == digest  # its prefix folder is in the store's cache, gone on disk
    assert store.get(digest) == b"first" and store.digests() == [digest] and store.clear_tmp() == 0


def test_config_keeps_urls_and_resolves_file_urls(tmp_path):
    (tmp_path / "raw").mkdir()
    (tmp_path / "pipeline.toml").write_text(
        '[store]\nblobs = "s3://bucket/blobs"\n[executor]\nkind = "dask"\naddress = "tcp://sched:8786"\n'
        f'processes = false\n[sources.a]\npath = "gs://bucket/raw"\n[sources.b]\npath = "file://{tmp_path}/raw"\n')
    cfg = load_config(tmp_path / "pipeline.toml")
    assert cfg.blob_location == "s3://bucket/blobs" and cfg.executor == "dask"
    assert cfg.address == "tcp://sched:8786" and cfg.processes is False
    assert cfg.sources == {"a": "gs://bucket/raw", "b": tmp_path / "raw"}
    (tmp_path / "pipeline.toml").write_text('[executor]\nkind = "ray"\n')
    with pytest.raises(ConfigError, match="executor.kind must be one of serial, process, dask"):
        load_config(tmp_path / "pipeline.toml")


def _demo_workspace(root: Path, memory_url: str) -> Path:
    """The demo workspace with its raw clips and its blobs on ``memory://``."""
    subprocess.run([sys.executable, "-m", "pipeline", "init", str(root), "--demo"], check=True, cwd=REPO,
                   capture_output=True)
    fs = fsspec.filesystem("memory")
    fs.put(str(root / "raw" / "demo"), memory_url[len("memory://") - 1:] + "/raw", recursive=True)
    toml = root / "pipeline.toml"
    text = toml.read_text()
    toml.write_text(text.replace('path = "raw/demo"', f'path = "{memory_url}/raw"')
                    .replace("[store]\n", f'[store]\nblobs = "{memory_url}/store"\n', 1))
    shutil.rmtree(root / "raw")  # nothing local is read
    return root


def _run(ws_root: Path, **options):
    from pipeline.progress import make_reporter
    from pipeline.runner import RunOptions, run_workspace
    from pipeline.worker import pin_thread_environment
    from pipeline.workspace import Workspace

    pin_thread_environment()
    ws = Workspace.open(ws_root)
    return ws, run_workspace(ws, RunOptions(**options), make_reporter(log_json=False, quiet=True))


def _content(ws) -> dict:
    m = ws.manifest(readonly=True)
    try:
        return m.dump_content()
    finally:
        m.close()


def test_memory_store_end_to_end_matches_a_local_run(tmp_path, memory_url):
    local = tmp_path / "local"
    subprocess.run([sys.executable, "-m", "pipeline", "init", str(local), "--demo"], check=True, cwd=REPO,
                   capture_output=True)
    ref, _ = _run(local, executor="serial")
    ws, summary = _run(_demo_workspace(tmp_path / "mem", memory_url), executor="serial")
    assert summary.ok and summary.executed == 151
    assert len(list((tmp_path / "source-cache").rglob("clip_*.npy"))) == 24  # fetched, verified copies
    assert _content(ws) == _content(ref)  # same keys, lineage and digests as on local disk
    mem_store = FsspecBlobStore(f"{memory_url}/store")
    assert mem_store.digest_set() == ref.blobs.digest_set()
    digest = next(iter(sorted(mem_store.digest_set())))
    assert mem_store.get(digest) == ref.blobs.get(digest)
    assert not (tmp_path / "mem" / ".motionpipe" / "cas").exists()  # only the manifest and lock are local
    # A rescan costs a listing: nothing is rehashed or rerun; a changed remote file reruns its clip.
    _, again = _run(tmp_path / "mem", executor="serial")
    assert again.executed == 0
    fs = fsspec.filesystem("memory")
    raw = sorted(fs.find(f"{memory_url[len('memory:/'):]}/raw"))[0]
    import numpy as np

    with fs.open(raw, "rb") as f:
        joints = np.load(f)
    with fs.open(raw, "wb") as f:
        np.save(f, joints * 2)
    _, changed = _run(tmp_path / "mem", executor="serial", stages=["load_clip"])
    assert [(s.stage, s.executed) for s in changed.stages] == [("load_clip", 1)]


def test_memory_store_with_dask_threads(tmp_path, memory_url):
    pytest.importorskip("distributed")
    ref, _ = _run(_demo_workspace(tmp_path / "serial", memory_url + "/a"), executor="serial")
    root = _demo_workspace(tmp_path / "dask", memory_url + "/b")
    toml = root / "pipeline.toml"
    toml.write_text(toml.read_text().replace("[executor]\n", "[executor]\nprocesses = false\n", 1))
    ws, summary = _run(root, executor="dask", workers=2, batch_size=4)
    assert summary.ok and summary.executed == 151
    assert _content(ws) == _content(ref)
    assert ws.blobs.digest_set() == ref.blobs.digest_set()


def test_memory_store_is_refused_for_worker_processes(tmp_path, memory_url):
    root = _demo_workspace(tmp_path / "ws", memory_url)
    with pytest.raises(ConfigError, match=r"store.blobs = 'memory://.*' is process-local"):
        _run(root, executor="process", workers=1)


def test_remote_source_files_reach_stages_as_verified_local_copies(tmp_path, memory_url):
    from pipeline.remote_sources import fetch_source_file

    fs = fsspec.filesystem("memory")
    url = f"{memory_url}/raw/S001C001P001R001A001.skeleton"
    fs.pipe_file(url[len("memory:/"):], b"frames")
    digest = hashlib.sha256(b"frames").hexdigest()
    local = fetch_source_file(url, "S001C001P001R001A001.skeleton", digest)
    assert Path(local).read_bytes() == b"frames"
    assert Path(local).name == "S001C001P001R001A001.skeleton"  # readers that parse file names still work
    with pytest.raises(SourceError, match="changed since the scan"):
        fetch_source_file(url, "S001C001P001R001A001.skeleton", hashlib.sha256(b"other").hexdigest())
    fs.rm_file(url[len("memory:/"):])
    assert fetch_source_file(url, "S001C001P001R001A001.skeleton", digest) == local  # cached by content
    with pytest.raises(SourceError, match="disappeared since the scan"):
        fetch_source_file(url, "S001C001P001R001A001.skeleton", hashlib.sha256(b"new").hexdigest())
    assert not list((tmp_path / "source-cache").rglob("*.part"))


def test_a_tampered_cached_source_file_is_refetched_not_returned(tmp_path, memory_url):
    """Every cache hit is re-hashed: changed bytes in the cache folder are replaced by the true ones,
    and with the remote file gone they are an error, never data."""
    from pipeline.remote_sources import fetch_source_file

    fs = fsspec.filesystem("memory")
    url = f"{memory_url}/raw/S001C001P001R001A001.skeleton"
    fs.pipe_file(url[len("memory:/"):], b"frames")
    digest = hashlib.sha256(b"frames").hexdigest()
    local = Path(fetch_source_file(url, "S001C001P001R001A001.skeleton", digest))
    local.write_bytes(b"FRAMES")  # same size, other bytes
    assert fetch_source_file(url, "S001C001P001R001A001.skeleton", digest) == str(local)
    assert local.read_bytes() == b"frames"
    local.write_bytes(b"fram")  # truncated, as by a crash of a non-atomic writer
    assert Path(fetch_source_file(url, "S001C001P001R001A001.skeleton", digest)).read_bytes() == b"frames"
    local.write_bytes(b"planted")
    fs.rm_file(url[len("memory:/"):])
    with pytest.raises(SourceError, match="disappeared since the scan"):
        fetch_source_file(url, "S001C001P001R001A001.skeleton", digest)
    assert not list((tmp_path / "source-cache").rglob("*.part"))


def test_a_run_reads_the_true_bytes_behind_a_tampered_source_cache(tmp_path, memory_url):
    import numpy as np
    ref, _ = _run(_demo_workspace(tmp_path / "a", memory_url + "/a"), executor="serial")
    cached = sorted((tmp_path / "source-cache").rglob("clip_*.npy"))
    assert len(cached) == 24
    for path in cached:  # still valid arrays, so a reader would not notice
        np.save(path.with_suffix(".tmp.npy"), np.load(path) * 2)
        path.with_suffix(".tmp.npy").replace(path)
    # same raw bytes under another root: same digests, so every fetch is a cache hit on a tampered copy
    ws, summary = _run(_demo_workspace(tmp_path / "b", memory_url + "/b"), executor="serial")
    assert summary.ok and summary.executed == 151
    assert _content(ws) == _content(ref)
    assert ws.blobs.digest_set() == ref.blobs.digest_set()
    for path in cached:
        assert hashlib.sha256(path.read_bytes()).hexdigest() == path.parent.name


def test_the_default_source_cache_is_private_and_checked(tmp_path, memory_url, monkeypatch):
    import os
    import tempfile

    from pipeline.remote_sources import cache_root, fetch_source_file

    monkeypatch.delenv("MOTIONPIPE_SOURCE_CACHE")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "shared-tmp"))
    (tmp_path / "shared-tmp").mkdir()
    root = tmp_path / "shared-tmp" / f"motionpipe-sources-{os.getuid()}"
    assert cache_root() == str(root)
    fs = fsspec.filesystem("memory")
    url = f"{memory_url}/raw/x.skeleton"
    fs.pipe_file(url[len("memory:/"):], b"frames")
    digest = hashlib.sha256(b"frames").hexdigest()
    assert Path(fetch_source_file(url, "x.skeleton", digest)).parent.parent.parent == root
    assert root.stat().st_mode & 0o777 == 0o700
    root.chmod(0o777)  # as if pre-created, open to everyone
    with pytest.raises(SourceError, match="not a folder owned by this user"):
        fetch_source_file(url, "x.skeleton", digest)
    shutil.rmtree(root)
    (tmp_path / "elsewhere").mkdir()
    root.symlink_to(tmp_path / "elsewhere")
    with pytest.raises(SourceError, match="MOTIONPIPE_SOURCE_CACHE"):
        fetch_source_file(url, "x.skeleton", digest)


def test_group_by_sizes_of_a_remote_source_come_from_its_listing(tmp_path, memory_url):
    """A stage grouping a remote source by byte size plans without reading or fetching the files."""
    from pipeline import Array, Input, Schema, Source, stage
    from pipeline.planner import Availability, Planner
    from pipeline.remote_sources import scan_remote_source
    from pipeline.scan import scan_source

    fs = fsspec.filesystem("memory")
    payload = {"a.txt": b"1 2 3", "b.txt": b"4 5 6 7 8 9", "c.txt": b""}
    for rel, data in payload.items():
        fs.pipe_file(f"{memory_url[len('memory:/'):]}/raw/{rel}", data)
        (tmp_path / rel).write_bytes(data)
    source = Source("raw", pattern="*.txt")
    remote = scan_remote_source(source, f"{memory_url}/raw", {})
    local = scan_source(source, tmp_path, {})
    expected = {rel[:-4]: len(data) for rel, data in payload.items()}
    assert {c: f.size for c, f in remote.files.items()} == expected == {c: f.size for c, f in local.files.items()}

    seen = {}

    def by_size(clip_ids, params, sizes):
        seen.update(sizes)
        return {"all": list(clip_ids)}

    @stage(name="grouped", version="1", inputs={"raw": Input("raw")}, output=Schema(name="sizes", version="1", body=Array("float64", (None,))), granularity="group",
           group_by=by_size)
    def grouped(raw, group_id):
        return None

    planner = Planner.__new__(Planner)  # _group needs neither the manifest nor the store for sources
    avail = Availability(files=remote.files, is_source=True)
    assert planner._group(grouped, None, avail, sorted(remote.files)) == {"all": ["a", "b", "c"]}
    assert seen == expected
    assert not (tmp_path / "source-cache").exists()  # nothing was fetched



def test_the_source_cache_is_trimmed_least_recently_used_first(tmp_path, memory_url, monkeypatch):
    import os

    from pipeline import remote_sources as rs

    fs = fsspec.filesystem("memory")
    copies = {}
    for i in range(4):
        data = bytes([i]) * 1000
        url = f"{memory_url}/raw/f{i}.bin"
        fs.pipe_file(url[len("memory:/"):], data)
        copies[i] = (url, f"f{i}.bin", hashlib.sha256(data).hexdigest())
    monkeypatch.setattr(rs, "CACHE_GRACE_S", 0.0)
    local = {}
    for i in range(3):
        local[i] = rs.fetch_source_file(*copies[i])
        os.utime(local[i], (1000.0 + i, 1000.0 + i))  # f0 oldest
    os.utime(local[0], (5000.0, 5000.0))  # ... until f0 is used again: f1 is now the oldest
    monkeypatch.setenv("MOTIONPIPE_SOURCE_CACHE_BYTES", "2500")  # room for two 1,000-byte copies
    local[3] = rs.fetch_source_file(*copies[3])
    kept = {p.name for p in (tmp_path / "source-cache").rglob("*.bin")}
    assert kept == {"f0.bin", "f3.bin"}  # f1 and f2, the least recently used, made room
    assert rs.fetch_source_file(*copies[1]) == local[1]  # a trimmed copy is simply fetched again
    os.utime(local[3], (1.0, 1.0))
    assert rs.fetch_source_file(*copies[3]) == local[3] and os.path.getmtime(local[3]) > 1000  # a hit is a use
    monkeypatch.setattr(rs, "CACHE_GRACE_S", 3600.0)  # recently used copies are never trimmed
    assert rs.trim_cache(str(tmp_path / "source-cache"), 0) == 0
    monkeypatch.setenv("MOTIONPIPE_SOURCE_CACHE_BYTES", "lots")
    with pytest.raises(SourceError, match="MOTIONPIPE_SOURCE_CACHE_BYTES must be a number"):
        rs.cache_limit()


def test_a_store_failure_is_not_the_clips_fault_but_a_changed_source_file_is(tmp_path, memory_url):
    """run_item tells the runner which failures quarantine a clip: a remote source file that changed
    since the scan does (SourceError, as before); a blob store that cannot serve a blob does not."""
    from pipeline import Array, Input, Schema, stage
    from pipeline.worker import Item, run_item

    @stage(name="echo", version="1", inputs={"raw": Input("raw")}, output=Schema(
        name="echo", version="1", body=Array("uint8", (None,))))
    def echo(raw):
        import numpy as np

        return np.frombuffer(raw.read_bytes(), dtype=np.uint8)

    fs = fsspec.filesystem("memory")
    url = f"{memory_url}/raw/a.txt"
    fs.pipe_file(url[len("memory:/"):], b"now")
    store = BlobStore(tmp_path / "store")
    store.ensure()
    changed = run_item(echo, None, store, Item("a", "k", {"raw": ("file", url, "a.txt", hashlib.sha256(b"then").hexdigest())}))
    assert not changed.ok and not changed.store_error and changed.error_type == "SourceError"
    missing = run_item(echo, None, store, Item("a", "k", {"raw": ("blob", "0" * 64)}))
    assert not missing.ok and missing.store_error and missing.error_type == "StoreUnavailable"
    assert "reading input 'raw'" in missing.message
