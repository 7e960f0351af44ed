"""The action-recognition evaluator: model, input representation, features, training, the stage."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.evaluation.recognition import (MotionRecognizer, extract_features, record_to_recognizer,
                                           recognizer_digest, recognizer_input, recognizer_to_record)
from stages.evaluation.recognizer_training import RecognizerParams, sample_joints, train_recognizer
from stages.steps.recognizers import train_recognizer_stage

J = 6


@pytest.fixture(autouse=True)
def _one_thread():  # small GRUs: a second OpenMP thread on a shared 2-core machine only slows them down
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def synthetic(n: int, seed: int, joints: int = J) -> tuple[list[np.ndarray], np.ndarray]:
    """3 classes: distinct pose offsets and sinusoid frequencies, random phase, position and length."""
    rng = np.random.default_rng(seed)
    clips, labels = [], []
    for i in range(n):
        c = i % 3
        T = int(rng.integers(20, 40))
        t = np.arange(T)[:, None, None] / 20.0
        base = np.zeros((1, joints, 3))
        base[0, :, 1] = np.linspace(0.0, 1.0, joints)
        base[0, 1:, 0] += 0.8 * (c - 1)
        freq = (0.5, 1.5, 3.0)[c]
        motion = base + 0.2 * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
        clips.append(motion + rng.normal(0, 0.02, (T, joints, 3)) + rng.normal(0, 1, 3))
        labels.append(c)
    return clips, np.array(labels)


def test_recognizer_input_centres_frame0_root_and_flattens_persons():
    rng = np.random.default_rng(0)
    one = rng.normal(size=(5, 4, 3))
    x = recognizer_input(one)
    assert x.shape == (5, 12) and x.dtype == np.float32
    np.testing.assert_allclose(x[0, :3], 0.0, atol=1e-7)
    np.testing.assert_allclose(recognizer_input(one + [1.0, -2.0, 3.0]), x, atol=1e-6)  # translation-invariant
    two = rng.normal(size=(5, 2, 4, 3))
    valid = np.ones((5, 2), bool)
    valid[3:, 1] = False
    y = recognizer_input(two, valid)
    assert y.shape == (5, 24)
    np.testing.assert_allclose(y[:, :12], recognizer_input(two[:, 0]), atol=1e-6)  # person 0 first, same origin
    np.testing.assert_allclose(y[:3, 12:], (two[:3, 1] - two[0, 0, 0]).reshape(3, -1), atol=1e-6)
    assert (y[3:, 12:] == 0).all()  # absent person
    for bad in (np.zeros((5, 3)), np.zeros((0, 4, 3)), np.full((2, 4, 3), np.nan)):
        with pytest.raises(ValueError, match="recognizer input"):
            recognizer_input(bad)


def test_shapes_gradient_and_last_valid_frame_pooling():
    model = MotionRecognizer(9, 4)
    assert [n for n, _ in model.named_children()] == ["recurrent", "linear1", "linear2"]  # the released names
    x = torch.randn(3, 7, 9)
    feats, logits = model(x, torch.tensor([7, 4, 1]))
    assert feats.shape == (3, 30) and logits.shape == (3, 4) and feats.abs().max() < 1
    logits.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    padded = x.clone()
    padded[1, 4:] = 100.0  # frames after the length do not count
    padded[2, 1:] = -5.0
    with torch.no_grad():
        a, _ = model(x, torch.tensor([7, 4, 1]))
        b, _ = model(padded, torch.tensor([7, 4, 1]))
        alone, _ = model(x[1:2, :4], torch.tensor([4]))
    torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    torch.testing.assert_close(a[1:2], alone, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="lengths"):
        model(x, torch.tensor([8, 1, 1]))


def test_hidden_init_options():
    clips = [np.random.default_rng(i).normal(size=(10 + i, 6)).astype(np.float32) for i in range(5)]
    zeros = MotionRecognizer(6, 3)
    seeded = MotionRecognizer(6, 3, hidden_init="seeded")
    random = MotionRecognizer(6, 3, hidden_init="random")
    seeded.load_state_dict(zeros.state_dict())
    random.load_state_dict(zeros.state_dict())
    z1, z2 = extract_features(zeros, clips, batch_size=2)[0], extract_features(zeros, clips, batch_size=2)[0]
    assert z1.dtype == np.float64 and z1.shape == (5, 30) and np.array_equal(z1, z2)
    s1, s2 = extract_features(seeded, clips, seed=3)[0], extract_features(seeded, clips, seed=3)[0]
    assert np.array_equal(s1, s2) and not np.allclose(s1, z1)
    assert not np.allclose(extract_features(seeded, clips, seed=4)[0], s1)
    r1, r2 = extract_features(random, clips)[0], extract_features(random, clips)[0]
    assert not np.allclose(r1, r2)  # the released behaviour: a new torch.randn state every call
    with pytest.raises(ValueError, match="generator"):
        seeded(torch.zeros(1, 3, 6), torch.tensor([3]))
    with pytest.raises(ValueError, match="hidden_init"):
        MotionRecognizer(6, 3, hidden_init="ones")


def test_protocol_seeds_the_released_random_state_per_pass():
    """The protocol's feature pass seeds torch's global RNG for "random" (ACTOR's fixseed): same seed,
    same features; another seed, other features; the caller's global RNG state is left as it was."""
    from stages.evaluation.action_protocol import MotionSet, _features

    clips = [np.random.default_rng(i).normal(size=(10 + i, J, 3)) for i in range(5)]
    s = MotionSet(clips, np.zeros(5, np.int64), np.array([c.shape[0] for c in clips]), [None] * 5,
                  [f"c{i}" for i in range(5)])
    random = MotionRecognizer(J * 3, 3, hidden_init="random")
    before = torch.get_rng_state()
    a, b, c = (_features(random, s, 2, seed)[0] for seed in (3, 3, 4))
    assert torch.equal(torch.get_rng_state(), before)
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_trained_on_synthetic_classes_separates_held_out_clips():
    train, y_train = synthetic(60, seed=0)
    test, y_test = synthetic(60, seed=1)
    params = RecognizerParams(max_steps=40, batch_size=16, lr=3e-3, window=None)
    model, report = train_recognizer([recognizer_input(c) for c in train], y_train, 3, params)
    assert report["steps"] == 40 and report["train_accuracy"] > 0.9 and report["clips"] == 60
    _, logits = extract_features(model, [recognizer_input(c) for c in test])
    accuracy = float(np.mean(logits.argmax(axis=1) == y_test))
    assert accuracy > 0.9, accuracy  # chance is 1/3


def test_window_zero_means_whole_clips_and_bad_inputs_are_refused():
    clips, labels = synthetic(6, seed=6)
    inputs = [recognizer_input(c) for c in clips]
    runs = [train_recognizer(inputs, labels, 3, RecognizerParams(max_steps=2, batch_size=3, window=w))
            for w in (None, 0, 8)]
    same = [torch.equal(a, b) for a, b in zip(runs[0][0].state_dict().values(), runs[1][0].state_dict().values())]
    assert all(same) and runs[0][1] == runs[1][1]  # TOML has no null: 0 = whole clips
    assert not all(torch.equal(a, b) for a, b in zip(runs[0][0].state_dict().values(),
                                                     runs[2][0].state_dict().values()))
    with pytest.raises(ValueError, match="do not fit 2 classes"):
        train_recognizer(inputs, labels, 2, RecognizerParams(max_steps=1))
    with pytest.raises(ValueError, match="one F"):
        train_recognizer([inputs[0], inputs[1][:, :3]], labels[:2], 3, RecognizerParams(max_steps=1))


def test_record_round_trip_gives_identical_features():
    clips = [recognizer_input(c) for c in synthetic(6, seed=2)[0]]
    for init in ("zeros", "seeded"):
        model = MotionRecognizer(J * 3, 3, hidden_init=init)
        record = recognizer_to_record(model, {"view": "synthetic", "class_names": {"0": "a"}})
        assert record["meta"]["kind"] == "recognizer" and record["meta"]["hidden_init"] == init
        back = record_to_recognizer(record)
        assert not back.training and back.config == model.config
        for a, b in zip(extract_features(model, clips, seed=1), extract_features(back, clips, seed=1)):
            assert np.array_equal(a, b)
        assert len(recognizer_digest(record)) == 64
        assert recognizer_digest(record) == recognizer_digest(recognizer_to_record(back, {"view": "x"}))
    with pytest.raises(ValueError, match="trained nothing"):
        record_to_recognizer({"weights": np.zeros(0, np.uint8), "meta": {"kind": "recognizer", "skipped": "why"}})


def _view_inputs(split_clips: dict[str, tuple[list[np.ndarray], np.ndarray]]) -> tuple[dict, dict]:
    """A tiny ``actor_humanact12`` view as the ``v_shards`` / ``v_shard_set`` stages output it."""
    from dags.views import ACTOR_HUMANACT12
    from stages.shards.format import encode_sample, write_shard

    shards, counts = {}, {}
    for split, (clips, labels) in split_clips.items():
        encoded = []
        for i, (joints, y) in enumerate(zip(clips, labels)):
            T = joints.shape[0]
            tensors = {"rot6d": np.zeros((T, 24, 6), np.float32), "poses": np.zeros((T, 72), np.float32),
                       "translation": (joints[:, 0] - joints[:1, 0]).astype(np.float32),
                       "joints3d": joints.astype(np.float32)}
            meta = {"length": T, "y": int(y), "label_space": "humanact12_coarse", "split": split,
                    "labels": [{"space": "humanact12_coarse", "id": int(y), "name": f"class{y}"}]}
            encoded.append(encode_sample(f"clip{i:03d}", tensors, meta))
        data, index = write_shard(encoded, "shard-00000.tar")
        shards[f"{split}/shard-00000"] = {"data": np.frombuffer(data, np.uint8).copy(), "index": index}
        counts[split] = len(clips)
    manifest = {"dataset": ACTOR_HUMANACT12.descriptor(), "splits": {}, "samples": counts}
    return shards, {"*": {"manifest": manifest}}


def test_stage_on_a_view_is_byte_deterministic_and_records_its_settings():
    clips, labels = synthetic(12, seed=3)
    shards, shard_set = _view_inputs({"train": (clips, labels)})
    params = RecognizerParams(max_steps=6, batch_size=4, window=16)
    a = train_recognizer_stage(shards, shard_set, params)
    b = train_recognizer_stage(shards, shard_set, params)
    assert a["weights"].tobytes() == b["weights"].tobytes() and a["meta"] == b["meta"]
    meta = a["meta"]
    assert meta["kind"] == "recognizer" and meta["view"] == "actor_humanact12" and meta["input_size"] == J * 3
    assert meta["num_classes"] == 12 and meta["class_names"] == {"0": "class0", "1": "class1", "2": "class2"}
    assert meta["steps"] == 6 and meta["clips"] == 12 and 0 <= meta["train_accuracy"] <= 1
    assert meta["params"]["window"] == 16
    model = record_to_recognizer(a)
    assert model.config["num_classes"] == 12  # the HumanAct12 coarse label space
    other = train_recognizer_stage(shards, shard_set, RecognizerParams(max_steps=6, batch_size=4, window=16, seed=1))
    assert recognizer_digest(other) != recognizer_digest(a)
    released = RecognizerParams(max_steps=3, batch_size=4, hidden_init="random")  # trains from the seeded generator
    r1, r2 = (train_recognizer_stage(shards, shard_set, released) for _ in range(2))
    assert r1["weights"].tobytes() == r2["weights"].tobytes() and r1["meta"] == r2["meta"]
    assert r1["meta"]["hidden_init"] == "random" and record_to_recognizer(r1).hidden_init == "random"


def test_stage_without_training_samples_gives_a_placeholder():
    clips, labels = synthetic(3, seed=4)
    shards, shard_set = _view_inputs({"test": (clips, labels)})
    with pytest.warns(Warning, match="no training samples"):
        record = train_recognizer_stage(shards, shard_set, RecognizerParams())
    assert record["meta"]["kind"] == "recognizer" and record["weights"].size == 0
    with pytest.raises(ValueError, match="trained nothing"):
        record_to_recognizer(record)
    with pytest.raises(ValueError, match="no 'val' samples"):
        train_recognizer_stage(shards, shard_set, RecognizerParams(split="val"))


def test_dsag_samples_add_each_persons_root():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(8, 2, 52, 3)).astype(np.float32)
    roots = rng.normal(size=(8, 2, 3))
    sample = {"__key__": "c", "x": x, "root_residual": np.concatenate([roots[:, 0], roots[:, 1] - roots[:, 0]], 1),
              "mask": np.ones((8, 2), bool), "json": {"length": 6}}
    joints, valid = sample_joints(sample)
    assert joints.shape == (6, 2, 52, 3) and valid.shape == (6, 2)
    np.testing.assert_allclose(joints, x[:6] + roots[:6, :, None, :], atol=1e-6)
    with pytest.raises(ValueError, match="joints3d"):
        sample_joints({"__key__": "c", "motion": x, "json": {}})
