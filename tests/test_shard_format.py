"""Tar shard sets (stages/shards/format.py): round trip, determinism, webdataset, safety, corruption."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import re
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.shards.format import (ShardError, ShardSet, canonical_json, decode_npy, encode_sample,
                                  escape_key, iter_tar_samples, unescape_key, verify_shard_set, write_shard,
                                  write_shard_set)

VIEW = {"view": "unit", "version": "1", "description": "unit-test view",
        "tensors": {"motion": {"dtype": "float32", "shape": [None, 263]},
                    "frames": {"dtype": "int64", "shape": [None]},
                    "contact": {"dtype": "bool", "shape": [None, 4]},
                    "fps": {"dtype": "float64", "shape": []}}}
TENSORS = VIEW["tensors"]
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
CLIP_IDS = ["HumanML3D/000001", "HumanML3D/M000001", "amass.CMU/01_01_poses", "kit~7", "naïve/ünïcode clip",
            "x" * 140, "z/0-d_empty"]


def make_clips(ids=CLIP_IDS, seed=0) -> list[tuple[str, dict, dict]]:
    """(clip_id, tensors, meta) sorted by clip id; the last clip has T = 0 (empty (0, 263) motion)."""
    rng = np.random.default_rng(seed)
    out = []
    for n, clip_id in enumerate(sorted(ids)):
        t = 0 if n == len(ids) - 1 else int(rng.integers(3, 12))
        tensors = {"motion": rng.standard_normal((t, 263)).astype(np.float32),
                   "frames": np.arange(t, dtype=np.int64) * 3 - 5,
                   "contact": rng.random((t, 4)) > 0.5,
                   "fps": np.float64(20.0)}
        meta = {"captions": ["a person walks → forwards", "人が歩く"], "labels": [n], "length": t, "fps": 20,
                "source": "synthetic", "split": "train"}
        out.append((clip_id, tensors, meta))
    return out


def build_set(root: Path, clips, per_shard=3, compression="none", stats=None, split="train") -> Path:
    encoded = [encode_sample(*c) for c in clips]
    shards = [write_shard(encoded[k:k + per_shard], f"shard-{k // per_shard:05d}", compression)
              for k in range(0, len(encoded), per_shard)]
    write_shard_set(root, VIEW, {split: shards}, stats)
    return root


def assert_sample_equal(got: dict, clip) -> None:
    clip_id, tensors, meta = clip
    assert got["__key__"] == clip_id
    assert got["json"] == {**meta, "clip_id": clip_id}
    assert set(got) == {"__key__", "json", *tensors}
    for name, arr in tensors.items():
        assert got[name].dtype == np.asarray(arr).dtype and got[name].shape == np.shape(arr), name
        np.testing.assert_array_equal(got[name], arr)


def replace_shard(root: Path, rel: str, data: bytes) -> None:
    """Overwrite a shard file; make shards.json (sha256, bytes) and a .tar's index (tar_bytes) agree."""
    (root / rel).write_bytes(data)
    if rel.endswith(".tar"):
        idx = root / rel.replace(".tar", ".idx.json")
        index = json.loads(idx.read_text())
        index["tar_bytes"] = len(data)
        idx.write_bytes(canonical_json(index))
    manifest = json.loads((root / "shards.json").read_text())
    for entries in manifest["splits"].values():
        for e in entries:
            if e["path"] == rel:
                e["sha256"], e["bytes"] = hashlib.sha256(data).hexdigest(), len(data)
    (root / "shards.json").write_bytes(canonical_json(manifest))


def collect(it) -> tuple[list[dict], ShardError | None]:
    """Samples yielded before a ShardError, and the error (``it`` may be a callable making the iterator)."""
    got = []
    try:
        for s in (it() if callable(it) else it):
            got.append(s)
    except ShardError as exn:
        return got, exn
    return got, None


# -- keys ---------------------------------------------------------------------------------------------


def test_escape_key_examples():
    assert escape_key("HumanML3D/000001") == "HumanML3D~2F000001"
    assert escape_key("a.b~c d") == "a~2Eb~7Ec~20d"
    assert escape_key("é") == "~C3~A9"
    assert escape_key("ok_-09AZ") == "ok_-09AZ"
    for bad in ["", "a.b", "~2e", "~41", "~C3", "~Z1", "a/b", "~"]:
        with pytest.raises(ValueError):
            unescape_key(bad)
    with pytest.raises(ValueError):
        escape_key("")


@given(st.text(min_size=1, max_size=60))
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
def test_escape_key_round_trip(clip_id):
    key = escape_key(clip_id)
    assert re.fullmatch(r"[A-Za-z0-9_~-]+", key) and "." not in key
    assert unescape_key(key) == clip_id


# -- round trip ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_round_trip(tmp_path, compression):
    clips = make_clips()
    mean = np.linspace(0, 1, 263, dtype=np.float32)
    build_set(tmp_path / "set", clips, compression=compression, stats={"mean": mean, "std": mean + 1})
    assert verify_shard_set(tmp_path / "set") == []
    ss = ShardSet(tmp_path / "set", "train", verify=True)
    assert len(ss) == len(clips) and ss.keys() == [c[0] for c in clips]
    assert ss.shard_sample_counts() == [3, 3, 1]
    suffix = ".tar" if compression == "none" else ".tar.zst"
    assert [p.name for p in ss.shard_paths()] == [f"shard-0000{k}{suffix}" for k in range(3)]
    assert all(p.is_file() and p.with_name(p.name.replace(suffix, ".idx.json")).is_file()
               for p in ss.shard_paths())
    for i, clip in enumerate(clips):
        assert_sample_equal(ss.sample(i), clip)
    assert_sample_equal(ss[-1], clips[-1])
    assert ss.sample(len(clips) - 1)["motion"].shape == (0, 263)
    assert ss.sample(0)["fps"].shape == () and ss.sample(0)["motion"].flags.writeable
    with pytest.raises(IndexError):
        ss.sample(len(clips))
    streamed = [s for j in range(3) for s in ss.iter_shard(j)]
    assert len(streamed) == len(clips)
    for got, clip in zip(streamed, clips):
        assert_sample_equal(got, clip)
    np.testing.assert_array_equal(ss.stats["std"], mean + 1)
    assert ss.stats["mean"].dtype == np.float32
    clone = pickle.loads(pickle.dumps(ss))  # DataLoader workers: no open files travel
    assert_sample_equal(clone.sample(4), clips[4])
    manifest = (tmp_path / "set" / "shards.json").read_bytes()
    assert manifest == canonical_json(json.loads(manifest)) and manifest.endswith(b"}\n")
    assert ss.manifest["samples"] == {"train": len(clips)} and ss.manifest["dataset"]["tensors"] == TENSORS


def test_all_splits_and_replacement(tmp_path):
    clips = make_clips()
    enc = [encode_sample(*c) for c in clips]
    root = tmp_path / "set"
    write_shard_set(root, VIEW, {"val": [write_shard(enc[4:], "shard-00000")],
                                 "train": [write_shard(enc[:2], "shard-00000"), write_shard(enc[2:4], "shard-00001")]})
    ss = ShardSet(root)  # all splits, manifest (sorted) order: train then val
    assert ss.keys() == [c[0] for c in clips] and len(ss) == len(clips)
    assert [p.relative_to(root).as_posix() for p in ss.shard_paths()] == [
        "train/shard-00000.tar", "train/shard-00001.tar", "val/shard-00000.tar"]
    assert ShardSet(root, "val").keys() == [c[0] for c in clips[4:]]
    with pytest.raises(ShardError, match="no split"):
        ShardSet(root, "test")
    write_shard_set(root, VIEW, {"train": [write_shard(enc[:1], "shard-00000")]})  # replaces the folder
    assert ShardSet(root).keys() == [clips[0][0]] and not (root / "val").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temp/old folders left


def test_writer_refuses_bad_input(tmp_path):
    clips = make_clips()
    enc = [encode_sample(*c) for c in clips]
    with pytest.raises(ValueError, match="increasing clip-id order"):
        write_shard([enc[1], enc[0]], "s")
    with pytest.raises(ValueError, match="must come last"):
        write_shard([[enc[0][-1], *enc[0][:-1]]], "s")
    with pytest.raises(ValueError, match="at least one sample"):
        write_shard([], "s")
    with pytest.raises(ValueError, match="does not match compression"):
        write_shard(enc[:1], "s.tar", "zstd")
    with pytest.raises(ValueError, match="different clip_id"):
        encode_sample("a", {}, {"clip_id": "b"})
    with pytest.raises(ValueError, match="not plain JSON"):
        encode_sample("a", {}, {"x": float("nan")})
    with pytest.raises(ValueError, match="object dtype"):
        encode_sample("a", {"m": np.array([None])}, {})
    with pytest.raises(ValueError, match="tensor name"):
        encode_sample("a", {"Motion": np.zeros(1)}, {})
    wrong = encode_sample("a", {**clips[0][1], "motion": np.zeros((2, 262), np.float32)}, {})
    with pytest.raises(ValueError, match=r"a\.motion\.npy: shape \[2, 262\]"):
        write_shard_set(tmp_path / "s", VIEW, {"train": [write_shard([wrong], "shard-00000")]})
    missing = encode_sample("a", {k: v for k, v in clips[0][1].items() if k != "fps"}, {})
    with pytest.raises(ValueError, match="declares"):
        write_shard_set(tmp_path / "s", VIEW, {"train": [write_shard([missing], "shard-00000")]})
    with pytest.raises(ValueError, match="continue the increasing"):
        write_shard_set(tmp_path / "s", VIEW, {"train": [write_shard(enc[2:3], "shard-00000"),
                                                         write_shard(enc[:1], "shard-00001")]})
    assert list(tmp_path.iterdir()) == []  # failed writes leave nothing behind


# -- determinism ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_deterministic_bytes(tmp_path, compression):
    enc = [encode_sample(*c) for c in make_clips()]
    again = [encode_sample(*c) for c in make_clips()]
    data, index = write_shard(enc, "shard-00000", compression)
    assert (data, index) == write_shard(again, "shard-00000", compression)
    swapped = [enc[0][1], enc[0][0], *enc[0][2:]]  # member order within a sample
    assert write_shard([swapped, *enc[1:]], "shard-00000", compression)[0] != data
    other = [encode_sample(*c) for c in make_clips(seed=1)]  # values
    assert write_shard(other, "shard-00000", compression)[0] != data
    for name in ("a", "b"):
        build_set(tmp_path / name, make_clips(), compression=compression, stats={"mean": np.ones(3)})
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert all((tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes() for f in files)
    if compression == "zstd":
        import zstandard

        params = zstandard.get_frame_parameters(data)
        assert params.has_checksum and params.content_size == index["tar_bytes"]


def test_tar_headers_are_pinned():
    enc = [encode_sample(*c) for c in make_clips()]
    data, index = write_shard(enc, "shard-00000")
    assert data[156:157] == b"0"  # first header is a regular file: no PAX global header
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        members = tar.getmembers()
        assert tar.pax_headers == {}
    assert [m.name for m in members] == [name for sample in enc for name, _ in sample]
    for m in members:
        assert (m.mtime, m.uid, m.gid, m.uname, m.gname, m.mode, m.type) == (0, 0, 0, "", "", 0o644, tarfile.REGTYPE)
    long_key = escape_key("x" * 140)
    assert any(len(m.name) > 100 and m.name.startswith(long_key) for m in members)  # PAX path records
    offsets = {f"{s['key']}.{k}": v for s in index["samples"] for k, v in s["members"].items()}
    assert offsets == {m.name: [m.offset_data, m.size] for m in members}
    assert len(data) == index["tar_bytes"] and len(data) % 10240 == 0


# -- webdataset ----------------------------------------------------------------------------------------


def _wds_samples(urls):
    wds = pytest.importorskip("webdataset")
    return list(wds.WebDataset(urls, shardshuffle=False, empty_check=False).decode())


def test_webdataset_reads_our_shards(tmp_path):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips)
    bare = tmp_path / "bare"  # the tars alone: neither indexes nor shards.json (no wids)
    bare.mkdir()
    urls = [str(shutil.copy(p, bare / p.name)) for p in ShardSet(root).shard_paths()]
    got = _wds_samples(urls)
    assert [s["__key__"] for s in got] == [escape_key(c[0]) for c in clips]
    for s, (clip_id, tensors, meta) in zip(got, clips):
        assert s["json"] == {**meta, "clip_id": clip_id}
        for name, arr in tensors.items():
            assert isinstance(s[f"{name}.npy"], np.ndarray) and s[f"{name}.npy"].dtype == np.asarray(arr).dtype
            np.testing.assert_array_equal(s[f"{name}.npy"], arr)
        assert unescape_key(s["__key__"]) == clip_id


@pytest.mark.skipif(shutil.which("zstd") is None, reason="zstd command-line tool not installed")
def test_webdataset_reads_zstd_shards_through_a_pipe(tmp_path):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips, compression="zstd")
    got = _wds_samples([f"pipe:zstd -dc {p}" for p in ShardSet(root).shard_paths()])
    assert [s["__key__"] for s in got] == [escape_key(c[0]) for c in clips]
    np.testing.assert_array_equal(got[1]["motion.npy"], clips[1][1]["motion"])


# -- safety --------------------------------------------------------------------------------------------


def _info(name, data=b"", type_=tarfile.REGTYPE, **kw):
    info = tarfile.TarInfo(name)
    info.size, info.type = len(data), type_
    for k, v in kw.items():
        setattr(info, k, v)
    return info, (io.BytesIO(data) if type_ == tarfile.REGTYPE else None)


def _tar(*members) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for info, data in members:
            tar.addfile(info, data)
    return buf.getvalue()


def _nul_name():
    info, data = _info("k.json", b"{}")
    info.pax_headers = {"path": "k\x00.json"}
    return info, data


MALICIOUS = {  # kind: (member, expected reason)
    "dotdot": (lambda: _info("../x.npy", b"\x93NUMPY"), "contains '..'"),
    "absolute": (lambda: _info("/abs.json", b"{}"), "absolute member name"),
    "backslash": (lambda: _info("a\\b.json", b"{}"), "NUL or backslash"),
    "nul": (_nul_name, "NUL or backslash"),
    "symlink": (lambda: _info("k.json", type_=tarfile.SYMTYPE, linkname="/etc/passwd"), "not a regular file"),
    "hardlink": (lambda: _info("k.json", type_=tarfile.LNKTYPE, linkname="other.json"), "not a regular file"),
    "directory": (lambda: _info("k", type_=tarfile.DIRTYPE), "not a regular file"),
    "device": (lambda: _info("k.json", type_=tarfile.CHRTYPE), "not a regular file"),
    "unexpected name": (lambda: _info("k.txt", b"hi"), "is not <key>.<tensor>.npy or <key>.json"),
}


@pytest.mark.parametrize("kind", sorted(MALICIOUS))
def test_refuses_malicious_members(tmp_path, kind, monkeypatch):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips, per_shard=7)
    good = encode_sample(*clips[0])
    make_member, reason = MALICIOUS[kind]
    evil = _tar(*(_info(n, d) for n, d in good), make_member())
    replace_shard(root, "train/shard-00000.tar", evil)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    ss = ShardSet(root)
    got, err = collect(lambda: ss.iter_shard(0))
    assert err is not None and "shard-00000.tar" in str(err) and reason in str(err)
    assert [s["__key__"] for s in got] == [clips[0][0]]  # the good sample before it is fine
    assert list(work.iterdir()) == [] and not (tmp_path / "x.npy").exists()  # nothing extracted
    assert any("shard-00000" in p and reason in p for p in verify_shard_set(root))
    with pytest.raises(ShardError, match=re.escape(reason)):
        list(iter_tar_samples(io.BytesIO(evil), "evil.tar"))


def test_refuses_missing_member_and_undecodable_bytes(tmp_path):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips, per_shard=7)
    key = escape_key(clips[1][0])
    enc = [encode_sample(*c) for c in clips]
    no_motion = [m for m in enc[1] if ".motion." not in m[0]]
    bad_json = [*enc[1][:-1], (enc[1][-1][0], b"{not json")]
    bad_npy = [(n, d[:-4]) if ".frames." in n else (n, d) for n, d in enc[1]]  # data shorter than header
    for sample, member in [(no_motion, f"{key}.motion.npy"), (bad_json, f"{key}.json"),
                           (bad_npy, f"{key}.frames.npy")]:
        replace_shard(root, "train/shard-00000.tar", write_shard([enc[0], sample, *enc[2:]], "shard-00000")[0])
        ss = ShardSet(root)
        got, err = collect(ss.iter_shard(0))
        assert err is not None and member in str(err) and "shard-00000.tar" in str(err)
        assert [s["__key__"] for s in got] == [clips[0][0]]  # the broken sample is never yielded
        assert_sample_equal(got[0], clips[0])


def test_manifest_paths_cannot_escape_the_root(tmp_path):
    root = build_set(tmp_path / "set", make_clips())
    manifest = json.loads((root / "shards.json").read_text())
    manifest["splits"]["train"][0]["path"] = "../../etc/passwd"
    (root / "shards.json").write_bytes(canonical_json(manifest))
    with pytest.raises(ShardError, match="unsafe path"):
        ShardSet(root)
    assert any("unsafe" in p for p in verify_shard_set(root))


# -- truncation and corruption ----------------------------------------------------------------------------


def _cuts(data: bytes, index: dict) -> list[int]:
    second = index["samples"][1]["members"]
    json_off, json_size = index["samples"][0]["members"]["json"]
    npy_off, npy_size = second["contact.npy"]
    boundary = -(-(json_off + json_size) // 512) * 512  # right after sample 0
    return [1, 511, boundary, boundary + 100, npy_off + npy_size // 2, npy_off + npy_size]


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_truncated_shard(tmp_path, compression):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips, per_shard=7, compression=compression)
    rel = ShardSet(root).shard_paths()[0].relative_to(root).as_posix()
    data = (root / rel).read_bytes()
    tar_bytes = data if compression == "none" else __import__("zstandard").ZstdDecompressor().decompress(data)
    index = json.loads((root / "train" / "shard-00000.idx.json").read_text())
    for cut in _cuts(tar_bytes, index):
        # 1. the stream parser alone on the cut tar: complete original samples, then ShardError
        got, err = collect(iter_tar_samples(io.BytesIO(tar_bytes[:cut]), "cut.tar", TENSORS, len(clips)))
        assert err is not None and "cut.tar" in str(err), cut
        assert len(got) < len(clips) and all(assert_sample_equal(g, c) is None for g, c in zip(got, clips))
        # 2. a cut file behind an intact manifest: refused up front, by streaming and random access
        stored = data[:cut] if compression == "none" else data[:max(1, len(data) * cut // len(tar_bytes))]
        (root / rel).write_bytes(stored)
        ss = ShardSet(root)
        with pytest.raises(ShardError, match="shard-00000.tar"):
            next(ss.iter_shard(0))
        with pytest.raises(ShardError, match="shard-00000.tar"):
            ss.sample(len(clips) - 1)
        assert any("shard-00000" in p for p in verify_shard_set(root))
        # 3. the same file with a manifest that agrees with it (sha256/size): the stream still refuses
        replace_shard(root, rel, stored)
        ss = ShardSet(root)
        got, err = collect(ss.iter_shard(0))
        assert err is not None and "shard-00000.tar" in str(err)
        assert all(assert_sample_equal(g, c) is None for g, c in zip(got, clips)) and len(got) < len(clips)
        with pytest.raises(ShardError, match="shard-00000.tar"):
            ss.sample(len(clips) - 1)
        replace_shard(root, rel, data)
    assert verify_shard_set(root) == []


def test_zstd_frame_damage(tmp_path):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips, per_shard=7, compression="zstd")
    rel = "train/shard-00000.tar.zst"
    data = (root / rel).read_bytes()
    for damaged, reason in [(data[:-3], "truncated zstd frame"), (data + b"\0", "bytes after the zstd frame"),
                            (data[:-1] + bytes([data[-1] ^ 1]), "checksum")]:
        replace_shard(root, rel, damaged)  # the manifest agrees: only the frame itself can tell
        got, err = collect(lambda: ShardSet(root).iter_shard(0))
        assert err is not None and reason in str(err) and "shard-00000.tar.zst" in str(err), damaged[-8:]
        assert all(assert_sample_equal(g, c) is None for g, c in zip(got, clips))
        with pytest.raises(ShardError, match="shard-00000.tar.zst"):
            ShardSet(root).sample(0)
    replace_shard(root, rel, data)
    assert len(list(ShardSet(root).iter_shard(0))) == len(clips)


def test_flipped_bytes_detected(tmp_path):
    clips = make_clips()
    root = build_set(tmp_path / "set", clips)
    index = json.loads((root / "train" / "shard-00001.idx.json").read_text())
    off, size = index["samples"][0]["members"]["motion.npy"]
    shard = root / "train" / "shard-00001.tar"
    data = bytearray(shard.read_bytes())
    data[off + size - 3] ^= 0x40  # inside the float payload: only the checksum can tell
    shard.write_bytes(bytes(data))
    problems = verify_shard_set(root)
    assert len(problems) == 1 and "shard-00001.tar" in problems[0] and "sha256" in problems[0]
    with pytest.raises(ShardError, match="shard-00001.tar"):
        ShardSet(root, verify=True)
    with pytest.raises(ShardError, match="sha256"):
        ShardSet(root).iter_shard(1)
    changed = list(ShardSet(root).iter_shard(1, verify=False))  # why verify is the default
    assert not np.array_equal(changed[0]["motion"], clips[3][1]["motion"])
    assert [s["__key__"] for s in ShardSet(root).iter_shard(0)] == [c[0] for c in clips[:3]]


def test_verify_reports_index_and_file_problems(tmp_path):
    root = build_set(tmp_path / "set", make_clips(), stats={"mean": np.zeros(2)})
    idx = root / "train" / "shard-00000.idx.json"
    index = json.loads(idx.read_text())
    index["samples"][1]["members"]["json"][0] += 512
    idx.write_bytes(canonical_json(index))
    (root / "train" / "shard-00002.tar").unlink()
    (root / "train" / "notes.txt").write_text("x")
    (root / "stats" / "mean.npy").write_bytes(b"garbage")
    problems = verify_shard_set(root)
    text = "\n".join(problems)
    assert "shard-00000.idx.json: member" in text and "index says" in text
    assert "shard-00002.tar: missing shard file" in text
    assert "notes.txt: extra file" in text and "mean.npy: unreadable stats" in text
    with pytest.raises(ShardError, match="problem"):
        ShardSet(root, verify=True)
    (root / "shards.json").write_text("{")
    assert "unreadable JSON" in verify_shard_set(root)[0]


@pytest.fixture(scope="module")
def fuzz_shard(tmp_path_factory):
    clips = make_clips(["a", "b.c", "d/e"])
    data, index = write_shard([encode_sample(*c) for c in clips], "shard-00000")
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        headers = [m.offset for m in tar.getmembers()]
    root = tmp_path_factory.mktemp("fuzz") / "set"
    write_shard_set(root, VIEW, {"train": [(data, index)]})
    return clips, data, root, headers


@given(st.data())
@FUZZ
def test_fuzz_stream_header_mutations(fuzz_shard, data):
    """Damaged tar headers: only ShardError, and every yielded sample equals the original."""
    clips, tar, _, headers = fuzz_shard
    buf = bytearray(tar)
    for _ in range(data.draw(st.integers(1, 3))):
        pos = data.draw(st.sampled_from(headers)) + data.draw(st.integers(0, 511))
        buf[pos] = data.draw(st.integers(0, 255))
    got, err = collect(iter_tar_samples(io.BytesIO(bytes(buf)), "fuzz.tar", TENSORS, len(clips)))
    assert len(got) <= len(clips)
    for g, c in zip(got, clips):
        assert_sample_equal(g, c)
    assert err is not None or len(got) == len(clips)


@given(st.data())
@FUZZ
def test_fuzz_corrupted_shard(fuzz_shard, data):
    """Any damage: iter_shard (checksummed) yields nothing; the raw stream raises only ShardError."""
    clips, tar, root, _ = fuzz_shard
    buf = bytearray(tar)
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(buf) - 1))
        buf[pos] = (buf[pos] + data.draw(st.integers(1, 255))) % 256
    corrupt = bytes(buf[:data.draw(st.integers(1, len(buf)))] if data.draw(st.booleans()) else buf)
    got, err = collect(iter_tar_samples(io.BytesIO(corrupt), "fuzz.tar", TENSORS, len(clips)))
    ids = [c[0] for c in clips]
    assert [g["__key__"] for g in got] == sorted(g["__key__"] for g in got) and all(g["__key__"] in ids for g in got)
    for g in got:  # structurally valid even when payload bytes changed
        assert set(g) == {"__key__", "json", *TENSORS} and g["motion"].shape[1:] == (263,)
    (root / "train" / "shard-00000.tar").write_bytes(corrupt)
    got, err = collect(lambda: ShardSet(root).iter_shard(0))
    if corrupt == tar:  # the damage happened to cancel out
        assert err is None and len(got) == len(clips)
    else:
        assert got == [] and err is not None and "shard-00000.tar" in str(err)


def test_decode_npy_matches_np_load():
    for arr in [np.arange(12, dtype=">i4").reshape(3, 4), np.asfortranarray(np.ones((3, 2))), np.float32(2.5),
                np.zeros((0, 263), np.float32), np.array([True, False]), np.zeros(3, dtype=[("a", "<f4")])]:
        raw = io.BytesIO()
        np.save(raw, arr, allow_pickle=False)
        for buf in (raw.getvalue(), bytearray(raw.getvalue())):
            got = decode_npy(buf)
            assert got.dtype == np.asarray(arr).dtype and got.shape == np.shape(arr) and got.flags.writeable
            np.testing.assert_array_equal(got, arr)
    with pytest.raises(ValueError, match="bytes"):
        decode_npy(raw.getvalue() + b"\0")
    obj = io.BytesIO()
    np.save(obj, np.array([None, 1]), allow_pickle=True)
    with pytest.raises(ValueError, match="object dtype"):
        decode_npy(obj.getvalue())


def test_index_entries_carry_the_sample_length_when_the_json_has_one():
    with_length = encode_sample("a", {"motion": np.zeros((7, 3), np.float32)}, {"length": 7})
    without = encode_sample("b", {"motion": np.zeros((2, 3), np.float32)}, {"caption": "no length"})
    _, index = write_shard([with_length, without], "shard-00000")
    assert index["samples"][0]["length"] == 7 and "length" not in index["samples"][1]
