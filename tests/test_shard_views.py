"""Shard grouping and the dataset views (stages/steps/shards.py, stages/shards/views.py)."""

from __future__ import annotations

import numpy as np

from stages.steps.shards import ShardParams, shard_groups


def test_fixed_count_per_split_in_sorted_order():
    ids = [f"test/c{i}" for i in range(3)] + [f"train/c{i}" for i in range(5)]
    groups = shard_groups(ids, ShardParams(samples_per_shard=2), {})
    assert groups == {"test/shard-00000": ["test/c0", "test/c1"], "test/shard-00001": ["test/c2"],
                      "train/shard-00000": ["train/c0", "train/c1"], "train/shard-00001": ["train/c2", "train/c3"],
                      "train/shard-00002": ["train/c4"]}


def test_target_bytes_keeps_at_least_one_sample_per_shard():
    ids = [f"train/c{i}" for i in range(5)]
    sizes = {"train/c0": 40, "train/c1": 50, "train/c2": 200, "train/c3": 10, "train/c4": 10}
    groups = shard_groups(ids, ShardParams(target_bytes=100), sizes)
    assert list(groups.values()) == [["train/c0", "train/c1"], ["train/c2"], ["train/c3", "train/c4"]]


def test_views_declare_the_tensors_they_build():
    from dags.views import VIEWS

    assert set(VIEWS) == {"hml263", "actor", "actor_humanact12", "actor_uestc", "actor_babel", "dsag", "dsag_ha12",
                          "t2m_codes"}
    for view in VIEWS.values():
        d = view.descriptor()
        assert d["view"] == view.name and set(d["tensors"]) == set(view.tensors)


def test_hml263_sample_carries_captions_split_and_lengths():
    from stages.shards.views import hml263_sample

    T = 50
    features = {"features": np.zeros((T, 263), np.float32), "joints": np.zeros((T, 22, 3), np.float32),
                "meta": {"fps": 20.0, "mode": "compat"}}
    joints = {"meta": {"clip_id": "M000001", "source": "humanml3d", "labels": [],
                       "captions": [{"text": "a person walks", "start": 0.0, "end": 0.0}],
                       "source_meta": {"split": "val", "dataset": "amass", "tokens": [["a/DET"]]}}}
    split, tensors, meta = hml263_sample(features, joints)
    assert split == "val" and set(tensors) == {"motion", "joints"}
    assert meta["length"] == T and meta["captions"][0]["text"] == "a person walks" and meta["source"] == "amass"
