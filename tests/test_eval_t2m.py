"""Text-to-motion evaluation: our evaluator, the T2M-GPT protocol (generation and VQ reconstruction),
the eval stages of the train_t2mgpt DAG and ``motionpipe eval`` on T2M-GPT stages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import motionpipe as mp

from pipeline.cli import main as cli_main
from pipeline.workspace import Workspace
from stages.evaluation import metrics
from stages.evaluation.t2m_evaluator import crop_window
from stages.evaluation import t2m_evaluator as E
from stages.evaluation import t2m_protocol as tp
from stages.shards.format import encode_sample, write_shard, write_shard_set

VERBS = ["walk", "run", "jump", "kick", "wave", "spin", "crawl", "squat"]
DIRS = ["forward", "backward", "left", "right"]
HML_VIEW = {"view": "hml263", "version": "1",
            "tensors": {"motion": {"dtype": "float32", "shape": [None, 263]},
                        "joints": {"dtype": "float32", "shape": [None, 22, 3]}}}


def _pair_motion(vi: int, di: int, frames: int, rng: np.random.Generator) -> np.ndarray:
    """A clip whose frequency encodes the verb and whose rotation block encodes the direction."""
    t = np.arange(frames)[:, None]
    m = np.zeros((frames, 263))
    m[:, 4:67] = np.sin(t * (0.1 + 0.08 * vi) + np.arange(63)[None] * 0.3)
    m[:, 67:193] = np.cos(np.arange(126)[None] * 0.2 * (di + 1))
    m[:, 0:4] = di - 1.5
    return (m + 0.1 * rng.standard_normal(m.shape)).astype(np.float32)


def pair_items(seed: int) -> list[tp.EvalItem]:
    """32 distinct caption <-> motion pairs (8 verbs x 4 directions)."""
    rng = np.random.default_rng(seed)
    out = []
    for vi, v in enumerate(VERBS):
        for di, d in enumerate(DIRS):
            tokens = ["a/DET", "person/NOUN", f"{v}/VERB", f"{d}/ADV"]
            out.append(tp.EvalItem(f"{vi}{di}", _pair_motion(vi, di, int(rng.integers(40, 80)), rng),
                                   [(f"a person {v}s {d}", tokens)]))
    return out


def test_text_inputs_follow_the_released_layout():
    vec = {"unk": np.zeros(3, np.float32), "sos": np.ones(3, np.float32), "eos": np.full(3, 2, np.float32),
           "left": np.full(3, 5, np.float32), "person": np.full(3, 7, np.float32)}
    words, pos, lens = E.text_inputs([["person/NOUN", "left/ADJ", "zebra/NOUN"]], vec.get)
    assert words.shape == (1, 22, 3) and pos.shape == (1, 22, 15) and lens.tolist() == [5]
    tags = [E.POS_ENUMERATOR[i] for i in pos[0].argmax(1)]
    assert tags[:6] == ["OTHER", "NOUN", "Loc_VIP", "OTHER", "OTHER", "OTHER"]  # VIP override, unknown word
    assert words[0, 0, 0] == 1 and words[0, 2, 0] == 5 and words[0, 3, 0] == 0 and words[0, 4, 0] == 2
    long, _, n = E.text_inputs([[f"w{i}/NOUN" for i in range(30)]], lambda w: np.ones(3, np.float32))
    assert n.tolist() == [22] and long.shape[1] == 22  # 20 tokens kept + sos + eos
    a, b = E.hashed_word_vector("walk"), E.hashed_word_vector("walk")
    assert a.shape == (300,) and np.array_equal(a, b) and not np.allclose(a, E.hashed_word_vector("run"))
    assert abs(float(a.std()) - 1.0) < 0.15


def test_our_evaluator_learns_caption_motion_pairs():
    torch.set_num_threads(1)
    state, meta = E.train_evaluator(pair_items(0), np.zeros(263), np.ones(263), preset="tiny", max_steps=80,
                                    lr=5e-3, seed=0)
    assert meta["kind"] == "t2m-evaluator" and meta["step"] == 80 and meta["loss"]["last"] < meta["loss"]["first"]
    ev = E.evaluator_from_state(state, meta, digest="d", where="test")
    fresh = pair_items(1)  # new noise and lengths, same caption -> motion rule
    t = ev.embed_texts([it.captions[0][1] for it in fresh])
    m = ev.embed_motions([it.motion[:40] for it in fresh])
    top = metrics.r_precision(t, m, batch=32)
    assert t.shape == (32, 32) and top[0] >= 0.25 and top[2] >= 0.5, top  # chance: 1/32 and 3/32 (measured 0.41, 0.81)
    again, _ = E.train_evaluator(pair_items(0), np.zeros(263), np.ones(263), preset="tiny", max_steps=3, seed=0)
    twice, _ = E.train_evaluator(pair_items(0), np.zeros(263), np.ones(263), preset="tiny", max_steps=3, seed=0)
    assert all(torch.equal(again[k], twice[k]) for k in again)  # deterministic


def write_hml(folder: Path, n_test: int = 14) -> Path:
    """An hml263 shard folder: a test split of caption/motion clips (one with a time-span caption)."""
    rng = np.random.default_rng(3)
    samples = []
    for i in range(n_test):
        vi, di = i % 8, i % 4
        motion = _pair_motion(vi, di, 48 + 4 * (i % 5), rng)
        caps = [{"text": f"a person {VERBS[vi]}s {DIRS[di]}", "start": 0.0, "end": 0.0}]
        tokens = [["a/DET", "person/NOUN", f"{VERBS[vi]}/VERB", f"{DIRS[di]}/ADV"]]
        if i == 0:
            caps.append({"text": "then stops", "start": 0.1, "end": 2.3})  # frames 2:46 -> its own item
            tokens.append(["then/ADV", "stop/VERB"])
        meta = {"length": len(motion), "fps": 20.0, "split": "test", "captions": caps, "tokens": tokens}
        samples.append(encode_sample(f"c{i:02d}", {"motion": motion, "joints": np.zeros((len(motion), 22, 3),
                                                                                          np.float32)}, meta))
    write_shard_set(folder, HML_VIEW, {"test": [write_shard(samples, "shard-00000")]},
                    {"t2m_mean": np.zeros(263, np.float32), "t2m_std": np.ones(263, np.float32)})
    return folder


def _evaluator(coemb: int = 16) -> E.T2MEvaluator:
    from dataclasses import replace

    torch.manual_seed(0)
    cfg = replace(E.PRESETS["tiny"], dim_coemb_hidden=coemb)
    return E.T2MEvaluator(E.build_modules(cfg), cfg, E.hashed_word_vector, np.zeros(263), np.ones(263),
                          kind="ours", digest="test")


def test_items_follow_the_reference_rules(tmp_path):
    items = tp.load_items(write_hml(tmp_path / "hml"), "test")
    keys = [it.key for it in items]
    assert keys == sorted(keys) and len(items) == 15 and "c00#1" in keys
    seg = items[keys.index("c00#1")]
    assert seg.motion.shape[0] == 44 and seg.captions[0][1] == ["then/ADV", "stop/VERB"]
    rng = np.random.default_rng(0)
    crops = {crop_window(50, rng)[1] for _ in range(200)}
    assert crops == {44, 48}  # (T // 4) * 4 or one unit fewer
    with pytest.raises(ValueError, match="no split 'val'"):
        tp.load_items(tmp_path / "hml", "val")


def _fake_generate(texts, generator):
    """Motions drawn from the torch generator: lengths 8..64 frames, values N(0, 1)."""
    out = []
    for _ in texts:
        n = 4 * int(torch.randint(2, 17, (1,), generator=generator))
        out.append(torch.randn(n, 263, generator=generator, dtype=torch.float64).numpy())
    return out


def test_generation_protocol_is_reproducible_from_the_seed(tmp_path):
    items = tp.load_items(write_hml(tmp_path / "hml"), "test")
    p = tp.ProtocolParams(repeats=2, batch_size=4, mm_texts=4, mm_generations=3, mm_pairs=2)
    ev = _evaluator()
    a, b = (tp.evaluate_generation(items, ev, _fake_generate, p) for _ in range(2))
    assert a == b
    m = a["metrics"]
    assert set(m) >= {"fid", "diversity", "multimodality", "matching_score", "r_precision_top1",
                      "real_r_precision_top3", "real_diversity"}
    assert m["r_precision_top1"]["n"] == 2 and len(m["r_precision_top1"]["values"]) == 2
    assert a["counts"]["scored_per_repeat"] == 12 and a["counts"]["diversity_times"] == 11  # 15 items, drop_last
    assert m["real_r_precision_top3"]["mean"] >= m["real_r_precision_top1"]["mean"]
    assert sum(r["real_count"] for r in a["lengths"]["classes"]) == 12
    other = tp.evaluate_generation(items, ev, _fake_generate, tp.ProtocolParams(
        repeats=2, seed=5, batch_size=4, mm_texts=4, mm_generations=3, mm_pairs=2))
    assert other["metrics"]["diversity"]["values"] != m["diversity"]["values"]
    r0, r0_again, r1 = tp.repetition(items, 0, p), tp.repetition(items, 0, p), tp.repetition(items, 1, p)
    assert [b.texts for b in r0] == [b.texts for b in r0_again] and [b.texts for b in r0] != [b.texts for b in r1]


def test_make_generate_decodes_codes_and_replaces_an_empty_sequence():
    from stages.models.t2mgpt_vq import VQ_PRESETS, VQVAE
    from stages.training.text_encoders import make_text_encoder

    torch.manual_seed(1)
    vq = VQVAE(VQ_PRESETS["tiny"]).eval()

    class TwoRows:  # the GPT's sample() contract: one int64 code tensor per caption
        def sample(self, feats, categorical=False, generator=None):
            assert feats.shape == (2, 512) and categorical
            return [torch.zeros(0, dtype=torch.long), torch.tensor([3, 4, 5])]

    mean, std = np.full(263, 2.0), np.full(263, 3.0)
    gen = tp.make_generate(vq, TwoRows(), make_text_encoder("hashing"), mean, std)
    a, b = gen(["a person walks", "a person runs"], torch.Generator())
    assert a.shape == (4, 263) and b.shape == (12, 263) and gen.stats == {"empty": 1, "calls": 2}
    with torch.no_grad():
        expect = vq.decode(torch.tensor([[1]]))[0].double().numpy() * 3.0 + 2.0  # code 1, de-normalised
    assert np.allclose(a, expect)


def test_identity_reconstruction_gives_zero_mpjpe_and_fid(tmp_path):
    items = [tp.EvalItem(f"k{i:02d}", it.motion, it.captions) for i, it in
             enumerate(pair_items(0) + pair_items(1))]
    p = tp.ProtocolParams(repeats=2, batch_size=32)
    ev = _evaluator(coemb=8)
    same = tp.evaluate_reconstruction(items, ev, lambda ms: [m.copy() for m in ms], p)["metrics"]
    assert same["mpjpe_mm"]["mean"] == 0.0 and same["mpjpe_root_aligned_mm"]["mean"] == 0.0
    assert abs(same["fid"]["mean"]) < 1e-6
    assert same["r_precision_top1"]["values"] == same["real_r_precision_top1"]["values"]

    def lift(ms):  # every RIC joint 1 cm higher: 21 of 22 joints move 10 mm
        out = [m.astype(np.float64) for m in ms]
        for m in out:
            m[:, 5:67:3] += 0.01
        return out

    moved = tp.evaluate_reconstruction(items, ev, lift, p)["metrics"]
    assert moved["mpjpe_mm"]["mean"] == pytest.approx(10.0 * 21 / 22, rel=1e-4)
    assert moved["mpjpe_root_aligned_mm"]["mean"] == pytest.approx(10.0 * 21 / 22, rel=1e-4)
    assert moved["fid"]["mean"] > 1e-6


# -- the DAG stages and the CLI --------------------------------------------------------------------------

EVAL_TOML = """[params.t2m_evaluator]
max_steps = 20
batch_size = 8
[params.eval_t2mgpt]
repeats = 2
batch_size = 2
mm_texts = 2
mm_generations = 3
mm_pairs = 2
[params.eval_t2mgpt_vq]
repeats = 2
batch_size = 2
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    from test_train_t2mgpt_dag import TOML

    root = tmp_path_factory.mktemp("t2m_eval_ws")
    mp("synth", "--out", str(root / "raw"), "--sources", "humanml3d", "--clips", "8", "--seed", "5")
    (root / "pipeline.toml").write_text(TOML + EVAL_TOML)
    mp("-C", str(root), "run")
    return root


def test_eval_stages_run_in_the_train_t2mgpt_dag(built):
    w = Workspace.open(built)
    ev = w.read_outputs("t2m_evaluator")["*"]
    assert ev["meta"]["kind"] == "t2m-evaluator" and ev["meta"]["step"] == 20
    gen, rec = w.read_outputs("eval_t2mgpt")["*"], w.read_outputs("eval_t2mgpt_vq")["*"]
    g, r = gen["metrics"], rec["metrics"]
    assert g["mode"] == "generation" and r["mode"] == "reconstruction"
    assert g["dataset"]["split"] == "test" and g["dataset"]["scored_per_repeat"] == 6
    assert g["protocol"]["seeds"] == [0, 1] and g["protocol"]["batch_size"] == 2
    assert g["evaluator"]["kind"] == "ours" and g["evaluator"]["digest"].startswith("sha256:")
    assert g["model"]["kind"] == "t2mgpt-gpt" and g["model"]["vq"]["stage"] == "t2mgpt_vq"
    for key in ("r_precision_top1", "matching_score", "diversity", "multimodality"):
        assert g["metrics"][key]["n"] == 2 and {"t2m_interval", "actor_interval", "ci95"} <= set(g["metrics"][key])
    assert r["metrics"]["mpjpe_mm"]["mean"] > 0 and "multimodality" not in r["metrics"]
    assert bytes(gen["length_plot_png"][:8]) == b"\x89PNG\r\n\x1a\n"
    assert "no-op" in mp("-C", str(built), "run").stdout


def test_motionpipe_eval_on_the_workspace_stage_matches_the_stage(built, tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    out = tmp_path / "m.json"
    code = cli_main(["-C", str(built), "eval", "t2mgpt_gpt", "--seeds", "2", "--batch-size", "2", "--mm-texts", "2",
                     "--mm-generations", "3", "--multimodality-pairs", "2", "-o", str(out)])
    assert code == 0
    cli = json.loads(out.read_text())
    stage = Workspace.open(built).read_outputs("eval_t2mgpt")["*"]["metrics"]
    assert cli["metrics"] == stage["metrics"] and cli["evaluator"]["digest"] == stage["evaluator"]["digest"]
    assert cli["evaluator"]["source"] == {"stage": "t2m_evaluator"}
    assert out.read_text() == json.dumps(cli, sort_keys=True, indent=2) + "\n"  # sorted keys


def test_eval_stage_on_too_small_a_test_split_says_so(built):
    from pipeline.stage import Notice
    from stages.steps.t2m_evaluation import T2MEvalParams, eval_vq_stage

    w = Workspace.open(built)
    inputs = (dict(w.read_outputs("hml263_shards").items()), {"*": w.read_outputs("hml263_shard_set")["*"]},
              {"*": w.read_outputs("t2mgpt_vq")["*"]}, {"*": w.read_outputs("t2m_evaluator")["*"]})
    with pytest.warns(Notice, match="fewer than one batch of 32"):
        out = eval_vq_stage(*inputs, T2MEvalParams())
    assert "6 items" in out["metrics"]["skipped"] and out["length_plot_png"].size == 0
