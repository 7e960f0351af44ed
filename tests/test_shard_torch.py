"""PyTorch views of shard sets (stages/shards/torch_data.py) on small generated shard sets."""

from __future__ import annotations

import multiprocessing
import pickle
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.shards.format import ShardError, encode_sample, write_shard, write_shard_set
from stages.shards.torch_data import (ShardIterableDataset, ShardMapDataset,
                                      collate_padded)

VIEW = {"view": "toy", "version": "1", "description": "generated clips",
        "tensors": {"motion": {"dtype": "float32", "shape": [None, 5]},
                    "joints": {"dtype": "float32", "shape": [None, 3, 3]},
                    "label": {"dtype": "int64", "shape": []}}}
MEAN = np.array([0.5, -1.0, 2.0, 0.0, 1.0], np.float32)
STD = np.array([2.0, 0.5, 4.0, 1.0, 8.0], np.float32)


def clip_id(i: int) -> str:
    return f"set/clip.{i:03d}"  # "/" and "." are escaped in the tar key


def clip_length(i: int) -> int:
    return 3 + (i * 7) % 23  # 3 .. 25 frames


def make_shards(root: Path, n: int = 24, per_shard: int = 4, split: str = "train", compression: str = "none",
                extra_split: int = 0) -> Path:
    """``n`` clips whose motion[t] = (t, i, noise...) and joints[t, 0, 0] = t, ``per_shard`` a shard
    (plus ``extra_split`` clips in a "val" split)."""
    rng = np.random.default_rng(7)
    encoded = []
    for i in range(n + extra_split):
        if i == n:
            split = "val"

        T = clip_length(i)
        motion = rng.standard_normal((T, 5)).astype(np.float32)
        motion[:, 0] = np.arange(T)
        motion[:, 1] = i
        joints = rng.standard_normal((T + 1, 3, 3)).astype(np.float32)  # one frame longer, like 263 vs joints
        joints[:, 0, 0] = np.arange(T + 1)
        meta = {"clip_id": clip_id(i), "length": T, "captions": [f"caption {i}"], "split": split}
        encoded.append(encode_sample(clip_id(i), {"motion": motion, "joints": joints,
                                                  "label": np.array(i % 3, np.int64)}, meta))
    suffix = ".tar.zst" if compression == "zstd" else ".tar"
    shards = [write_shard(encoded[k:min(k + per_shard, n)], f"shard-{k // per_shard:05d}{suffix}", compression)
              for k in range(0, n, per_shard)]
    splits = {"train": shards}
    if extra_split:
        splits["val"] = [write_shard(encoded[n:], "shard-00000.tar")]
    write_shard_set(root, VIEW, splits,
                    stats={"mean": MEAN, "std": STD, "t2m_mean": MEAN + 1, "t2m_std": STD * 2})
    return root


@pytest.fixture(scope="module")
def shard_root(tmp_path_factory) -> Path:
    return make_shards(tmp_path_factory.mktemp("shards") / "set")


@pytest.fixture(scope="module")
def few_shards(tmp_path_factory) -> Path:
    return make_shards(tmp_path_factory.mktemp("few") / "set", n=22, per_shard=6)  # 4 shards


def ids(samples) -> list[str]:
    return [s["__key__"] for s in samples]


def all_slots(root: Path, world: int, workers: int, **kw) -> list[list[str]]:
    return [ids(ShardIterableDataset(root, "train", rank=r, world_size=world, **kw).iter_slot(w, workers))
            for r in range(world) for w in range(workers)]


# -- map vs stream ---------------------------------------------------------------------------------

def test_map_and_iterable_give_the_same_samples_in_order(shard_root):
    mapped = ShardMapDataset(shard_root, "train", crop="start")
    streamed = list(ShardIterableDataset(shard_root, "train", crop="start", shuffle=False))
    assert len(mapped) == 24 and ids(streamed) == mapped.keys() == [clip_id(i) for i in range(24)]
    for i, s in enumerate(streamed):
        m = mapped[i]
        assert m["__key__"] == s["__key__"] and m["json"] == s["json"] and m["length"] == s["length"]
        for name in ("motion", "joints", "label"):
            assert m[name].dtype == s[name].dtype and torch.equal(m[name], s[name])
    first = mapped[0]
    assert first["motion"].shape == (clip_length(0), 5) and first["label"].shape == ()
    assert torch.equal(first["motion"][:, 0], torch.arange(clip_length(0), dtype=torch.float32))
    assert first["joints"].shape == (clip_length(0), 3, 3)  # cut to the common length
    assert first["json"]["captions"] == ["caption 0"] and mapped[-1]["__key__"] == clip_id(23)
    with pytest.raises(IndexError):
        mapped[24]


def test_random_crops_agree_between_views_and_shuffled_stream(shard_root):
    opts = dict(window=8, unit_length=4, crop="random", seed=3)
    mapped = ShardMapDataset(shard_root, "train", **opts)
    mapped.set_epoch(2)
    stream = ShardIterableDataset(shard_root, "train", shuffle=True, shuffle_buffer=5, **opts)
    stream.set_epoch(2)
    streamed = {s["__key__"]: s for s in stream}
    assert sorted(streamed) == sorted(mapped.keys())
    assert list(streamed) != mapped.keys()  # shuffled
    for i in range(len(mapped)):
        m = mapped[i]
        assert m["start"] == streamed[m["__key__"]]["start"]
        assert torch.equal(m["motion"], streamed[m["__key__"]]["motion"])


# -- partition over ranks and workers -------------------------------------------------------------

@pytest.mark.parametrize("fixture, regime", [("shard_root", "shards"), ("few_shards", "samples")])
def test_two_ranks_three_workers_cover_every_sample_once(fixture, regime, request):
    root = request.getfixturevalue(fixture)
    total = len(ShardMapDataset(root, "train"))
    ds = ShardIterableDataset(root, "train", rank=1, world_size=2)
    shards, dealt = ds.plan(worker=2, num_workers=3)
    assert (dealt is None) == (regime == "shards")
    for epoch in (0, 1):
        slots = []
        for r in range(2):
            for w in range(3):
                d = ShardIterableDataset(root, "train", rank=r, world_size=2, seed=5)
                d.set_epoch(epoch)
                slots.append(ids(d.iter_slot(w, 3)))
        union = [k for slot in slots for k in slot]
        assert Counter(union).most_common(1)[0][1] == 1  # no duplicates
        assert len(union) == total and set(union) == set(ShardMapDataset(root, "train").keys())
        assert all(slots)  # every slot gets work
        if regime == "samples":
            assert max(map(len, slots)) - min(map(len, slots)) <= 1


def test_samples_regime_counts_after_min_length(few_shards):
    slots = all_slots(few_shards, 2, 3, min_length=10, shuffle=False)
    union = [k for slot in slots for k in slot]
    expected = [clip_id(i) for i in range(22) if clip_length(i) >= 10]
    assert sorted(union) == expected and len(union) == len(set(union))
    assert max(map(len, slots)) - min(map(len, slots)) <= 1


def test_forced_shard_partition_with_too_few_shards_still_has_no_duplicates(few_shards):
    slots = all_slots(few_shards, 2, 3, partition="shards")
    union = [k for slot in slots for k in slot]
    assert sorted(union) == sorted(set(union)) and len(union) == 22
    assert sum(1 for s in slots if not s) == 2  # 4 shards over 6 slots


def test_rank_and_world_default_to_torch_distributed(shard_root, monkeypatch):
    import torch.distributed as dist

    monkeypatch.setattr(dist, "is_initialized", lambda: True)
    monkeypatch.setattr(dist, "get_rank", lambda group=None: 1)
    monkeypatch.setattr(dist, "get_world_size", lambda group=None: 2)
    ds = ShardIterableDataset(shard_root, "train", shuffle=False)
    assert (ds.rank, ds.world_size) == (1, 2)
    explicit = ShardIterableDataset(shard_root, "train", shuffle=False, rank=1, world_size=2)
    assert ids(ds) == ids(explicit) and len(ids(ds)) == 12


# -- shuffling and epochs -------------------------------------------------------------------------

def test_stream_order_repeats_per_seed_and_epoch_and_changes_across_epochs(shard_root):
    def order(seed: int, epoch: int, rank: int = 0) -> list[str]:
        ds = ShardIterableDataset(shard_root, "train", seed=seed, shuffle_buffer=6, rank=rank, world_size=2)
        ds.set_epoch(epoch)
        return ids(ds.iter_slot(1, 2))

    assert order(0, 0) == order(0, 0) and order(0, 3) == order(0, 3)
    assert order(0, 0) != order(0, 1)
    assert order(0, 0) != order(1, 0)
    assert sorted(order(0, 0)) != sorted(order(0, 0, rank=1))  # ranks read different samples
    plain = ShardIterableDataset(shard_root, "train", shuffle=False)
    plain.set_epoch(4)
    assert ids(plain) == [clip_id(i) for i in range(24)]


def test_random_crop_depends_on_seed_epoch_and_sample_only(shard_root):
    def starts(seed: int, epoch: int) -> list[int]:
        ds = ShardMapDataset(shard_root, "train", window=4, seed=seed)
        ds.set_epoch(epoch)
        return [ds[i]["start"] for i in range(len(ds))]

    assert starts(0, 0) == starts(0, 0)
    assert starts(0, 0) != starts(0, 1) and starts(0, 0) != starts(1, 0)
    a = ShardMapDataset(shard_root, "train", window=4, min_length=12)
    b = ShardMapDataset(shard_root, "train", window=4)
    for i in range(len(a)):  # filtering does not move the crops of the kept samples
        assert a[i]["start"] == b[a.sample_index(i)]["start"]


# -- crops, lengths, normalisation ----------------------------------------------------------------

@pytest.mark.parametrize("crop", ["random", "start", "center"])
def test_crops_respect_lengths_windows_and_unit_length(shard_root, crop):
    ds = ShardMapDataset(shard_root, "train", window=8, unit_length=4, crop=crop, seed=1)
    seen_starts = set()
    for i in range(len(ds)):
        s = ds[i]
        T = clip_length(i)
        L = min((T // 4) * 4, 8)
        assert s["length"] == L and s["motion"].shape == (L, 5) and s["joints"].shape == (L, 3, 3)
        assert 0 <= s["start"] <= T - L
        expected = {"start": 0, "center": (T - L) // 2}.get(crop, s["start"])
        assert s["start"] == expected
        frames = torch.arange(s["start"], s["start"] + L, dtype=torch.float32)
        assert torch.equal(s["motion"][:, 0], frames) and torch.equal(s["joints"][:, 0, 0], frames)
        assert torch.all(s["motion"][:, 1] == i)
        seen_starts.add(s["start"])
    if crop == "random":
        assert len(seen_starts) > 3


def test_min_length_filters_from_json_lengths(shard_root, monkeypatch):
    import stages.shards.torch_data as td

    def no_tensor_reads(*a, **k):
        raise AssertionError("tensors decoded while filtering")

    monkeypatch.setattr(td, "_decode_npy", no_tensor_reads)
    ds = ShardMapDataset(shard_root, "train", min_length=15)
    expected = [clip_id(i) for i in range(24) if clip_length(i) >= 15]
    assert ds.keys() == expected and len(ds) == len(expected) < 24
    assert list(ds.lengths) == [clip_length(i) for i in range(24)]
    monkeypatch.undo()
    assert [ds[i]["json"]["length"] for i in range(len(ds))] == [clip_length(i) for i in range(24)
                                                                 if clip_length(i) >= 15]
    assert ids(ShardIterableDataset(shard_root, "train", min_length=15, shuffle=False)) == expected
    bounded = [clip_id(i) for i in range(24) if 5 <= clip_length(i) <= 12]  # e.g. T2M-GPT: 40 <= T <= 199
    assert ShardMapDataset(shard_root, "train", min_length=5, max_length=12).keys() == bounded
    assert ids(ShardIterableDataset(shard_root, "train", min_length=5, max_length=12, shuffle=False)) == bounded


def test_windows_batch_to_a_full_mask_when_min_length_is_the_window(shard_root):
    ds = ShardMapDataset(shard_root, "train", window=12, unit_length=4, min_length=12)  # T2M-GPT VQ style
    batch = collate_padded([ds[i] for i in range(len(ds))])
    assert batch["motion"].shape == (len(ds), 12, 5) and bool(batch["mask"].all())
    assert torch.equal(batch["lengths"], torch.full((len(ds),), 12))


@pytest.mark.parametrize("prefix, shift, scale", [("", 0, 1), (True, 0, 1), ("t2m", 1, 2), ("t2m_", 1, 2)])
def test_normalize_uses_the_stored_stats(shard_root, prefix, shift, scale):
    raw = ShardMapDataset(shard_root, "train", crop="start")
    norm = ShardMapDataset(shard_root, "train", crop="start", normalize=prefix)
    for i in (0, 5, 23):
        expected = (raw[i]["motion"] - torch.from_numpy(MEAN + shift)) / torch.from_numpy(STD * scale)
        got = norm[i]["motion"]
        assert got.dtype == torch.float32 and torch.allclose(got, expected, atol=1e-6)
        assert torch.equal(norm[i]["joints"], raw[i]["joints"])  # only the named tensor
    stream = next(iter(ShardIterableDataset(shard_root, "train", crop="start", normalize=prefix, shuffle=False)))
    assert torch.equal(stream["motion"], norm[0]["motion"])


def test_bad_options_name_the_problem(shard_root):
    with pytest.raises(ValueError, match="vq_mean"):
        ShardMapDataset(shard_root, "train", normalize="vq")
    with pytest.raises(ValueError, match="normalize_tensor"):
        ShardMapDataset(shard_root, "train", normalize="", tensors=["joints"])
    with pytest.raises(ValueError, match="'poses'"):
        ShardMapDataset(shard_root, "train", tensors=["poses"])
    with pytest.raises(ValueError, match="crop"):
        ShardMapDataset(shard_root, "train", crop="middle")
    with pytest.raises(ValueError, match="split 'test'"):
        ShardMapDataset(shard_root, "test")
    with pytest.raises(ValueError, match="rank 2"):
        ShardIterableDataset(shard_root, "train", rank=2, world_size=2)


def test_tensor_subset_and_truncated_shard(tmp_path):
    root = make_shards(tmp_path / "set", n=8, per_shard=4)
    ds = ShardMapDataset(root, "train", tensors=["motion"])
    assert set(ds[5]) == {"motion", "json", "length", "start", "__key__"}
    tagged = ShardMapDataset(root, "train", tensors=["motion"], transform=lambda s: {**s, "twice": 2 * s["motion"]})
    assert torch.equal(tagged[5]["twice"], 2 * ds[5]["motion"])
    shard = root / "train" / "shard-00001.tar"
    shard.write_bytes(shard.read_bytes()[:1500])
    fresh = ShardMapDataset(root, "train", tensors=["motion"], min_length=0)  # lengths come from the index
    assert fresh[0]["motion"].shape[1] == 5  # shard 0 is intact
    with pytest.raises(ShardError, match="shard-00001"):
        fresh[7]


def test_batched_access_equals_single_access(shard_root):
    ds = ShardMapDataset(shard_root, "train", window=8, normalize="", min_length=5)
    picks = [7, 0, 3, -1, 7]
    for got, i in zip(ds.__getitems__(picks), picks):
        want = ds[i]
        assert got["__key__"] == want["__key__"] and torch.equal(got["motion"], want["motion"])


def test_all_splits_and_zstd_shards(tmp_path):
    both = ShardMapDataset(make_shards(tmp_path / "both", n=10, extra_split=3), None, crop="start")
    assert both.keys() == [clip_id(i) for i in range(13)] and both[12]["json"]["split"] == "val"
    plain = ShardMapDataset(make_shards(tmp_path / "plain", n=10), "train", window=4, seed=9)
    packed = ShardMapDataset(make_shards(tmp_path / "zstd", n=10, compression="zstd"), "train", window=4, seed=9)
    assert packed.keys() == plain.keys()
    for a, b in zip(packed.__getitems__(list(range(10))), (plain[i] for i in range(10))):
        assert a["start"] == b["start"] and torch.equal(a["motion"], b["motion"]) and a["json"] == b["json"]
    streamed = ShardIterableDataset(tmp_path / "zstd", "train", window=4, seed=9, shuffle=False)
    assert [s["start"] for s in streamed] == [plain[i]["start"] for i in range(10)]


def test_member_that_does_not_match_the_declared_tensor_is_refused(tmp_path):
    import json

    root = make_shards(tmp_path / "set", n=4)
    manifest = json.loads((root / "shards.json").read_text())
    manifest["dataset"]["tensors"]["motion"]["dtype"] = "float64"
    (root / "shards.json").write_text(json.dumps(manifest))
    with pytest.raises(ShardError, match=r"motion\.npy.*declared float64"):
        ShardMapDataset(root, "train")[1]


# -- collate ---------------------------------------------------------------------------------------

def test_collate_pads_time_axis_and_builds_masks(shard_root):
    ds = ShardMapDataset(shard_root, "train", crop="start")
    items = [ds[i] for i in (0, 1, 2)]
    lengths = [clip_length(i) for i in (0, 1, 2)]
    batch = collate_padded(items, pad_value=-7.0)
    T = max(lengths)
    assert batch["motion"].shape == (3, T, 5) and batch["joints"].shape == (3, T, 3, 3)
    assert batch["label"].shape == (3,) and batch["label"].dtype == torch.int64
    assert batch["lengths"].dtype == torch.long and batch["lengths"].tolist() == lengths
    assert batch["mask"].dtype == torch.bool and batch["mask"].shape == (3, T)
    assert batch["mask"].sum(1).tolist() == lengths
    for b, L in enumerate(lengths):
        assert torch.equal(batch["motion"][b, :L], items[b]["motion"])
        assert bool((batch["motion"][b, L:] == -7.0).all())
    assert batch["keys"] == [clip_id(i) for i in (0, 1, 2)] and batch["json"][1]["length"] == lengths[1]
    assert batch["start"].tolist() == [0, 0, 0]
    bad = [dict(items[0], motion=torch.zeros(4, 5)), dict(items[1], motion=torch.zeros(5, 6))]
    with pytest.raises(ValueError, match="'motion'"):
        collate_padded(bad)
    flags = collate_padded([dict(items[0], flag=torch.ones(2, dtype=torch.bool)),
                            dict(items[1], flag=torch.ones(3, dtype=torch.bool))])["flag"]
    assert flags.tolist() == [[True, True, False], [True, True, True]]


# -- DataLoader ------------------------------------------------------------------------------------

def test_datasets_pickle_after_use(shard_root):
    ds = ShardMapDataset(shard_root, "train", window=4)
    first = ds[3]
    copy = pickle.loads(pickle.dumps(ds))
    assert torch.equal(copy[3]["motion"], first["motion"])
    stream = ShardIterableDataset(shard_root, "train", shuffle=False)
    next(iter(stream))
    assert ids(pickle.loads(pickle.dumps(stream))) == ids(stream)


def test_dataloader_with_two_fork_workers(shard_root):
    from torch.utils.data import DataLoader

    mapped = ShardMapDataset(shard_root, "train", window=8, unit_length=4, seed=2)
    mapped.set_epoch(1)
    loader = DataLoader(mapped, batch_size=5, num_workers=2, collate_fn=collate_padded)
    keys = [k for batch in loader for k in batch["keys"]]
    assert keys == mapped.keys()
    batches = list(loader)
    assert torch.equal(batches[1]["motion"], collate_padded([mapped[i] for i in range(5, 10)])["motion"])

    stream = ShardIterableDataset(shard_root, "train", seed=2, window=8)
    stream.set_epoch(1)
    loader = DataLoader(stream, batch_size=4, num_workers=2, collate_fn=collate_padded)
    streamed = [k for batch in loader for k in batch["keys"]]
    assert sorted(streamed) == sorted(mapped.keys()) and len(streamed) == 24
    expected = [ids(stream.iter_slot(w, 2)) for w in range(2)]
    assert sorted(streamed) == sorted(expected[0] + expected[1]) and expected[0] and expected[1]


def test_dataloader_with_spawn_workers(shard_root):
    from torch.utils.data import DataLoader

    ctx = multiprocessing.get_context("spawn")  # the datasets are pickled into fresh interpreters
    mapped = ShardMapDataset(shard_root, "train", window=4, seed=4)
    mapped[0]  # descriptors opened here must not travel
    loader = DataLoader(mapped, batch_size=6, num_workers=2, collate_fn=collate_padded,
                        multiprocessing_context=ctx)
    batches = list(loader)
    assert [k for b in batches for k in b["keys"]] == mapped.keys()
    assert torch.equal(batches[3]["motion"], collate_padded([mapped[i] for i in range(18, 24)])["motion"])
