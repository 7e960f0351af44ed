"""The action-conditioned evaluation protocol: eval stages of train_umcvae / train_dsag on tiny
synthetic workspaces, the length analysis, skipped placeholders."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.workspace import Workspace

UMCVAE_TOML = """[run]
dag = "train_umcvae"
[executor]
kind = "serial"
[sources.humanact12]
path = "raw/humanact12"
[sources.humanact12_actor]
path = "raw/HumanAct12Poses"
[params.umcvae_humanact12]
max_steps = 10
batch_size = 4
[params.recognizer_humanact12]
max_steps = 40
batch_size = 8
lr = 5e-3
[params.eval_umcvae_humanact12]
seeds = 2
"""

DSAG_TOML = """[run]
dag = "train_dsag"
[executor]
kind = "serial"
[sources.ntu]
path = "raw/xpose/ntu"
[sources.expose]
path = "raw/xpose/expose"
[params.ntu_xpose_sequence]
classes = "all"
[params.dsag_ntu]
max_steps = 3
batch_size = 2
[params.recognizer_ntu]
max_steps = 20
[params.eval_dsag_ntu]
seeds = 2
"""

SEEDS = 2


def build_workspace(root: Path, toml: str, synth: list[str]) -> Path:
    """A synthetic workspace whose DAG ran once (kept for the session: built once per root)."""
    done = root / ".built"
    if done.exists():
        return root
    root.mkdir(parents=True, exist_ok=True)
    assert main(["synth", "--out", str(root / "raw"), *synth]) == 0
    (root / "pipeline.toml").write_text(toml)
    assert main(["-C", str(root), "run"]) == 0
    done.write_text("ok")
    return root


def umcvae_workspace(factory) -> Path:
    return build_workspace(factory.getbasetemp() / "eval_umcvae_ws", UMCVAE_TOML,
                           ["--sources", "humanact12", "--clips", "8", "--seed", "2"])


@pytest.fixture(scope="module")
def umcvae_ws(tmp_path_factory) -> Path:
    return umcvae_workspace(tmp_path_factory)


# -- the length analysis ------------------------------------------------------------------------------

def test_length_table_on_a_hand_made_example():
    from stages.evaluation.lengths import length_table

    table = length_table([10, 20, 40, 5], [0, 0, 2, 3], [12, 16, 30], [0, 2, 2], {0: "walk", 2: "jump"})
    assert table == {"classes": [
        {"class_id": 0, "name": "walk", "real_mean": 15.0, "generated_mean": 12.0, "real_count": 2,
         "generated_count": 1},
        {"class_id": 2, "name": "jump", "real_mean": 40.0, "generated_mean": 23.0, "real_count": 1,
         "generated_count": 2},
        {"class_id": 3, "name": "3", "real_mean": 5.0, "generated_mean": None, "real_count": 1,
         "generated_count": 0}]}
    with pytest.raises(ValueError, match="must match"):
        length_table([1, 2], [0], [], [])


def test_length_plot_png_is_deterministic_and_undated():
    from stages.evaluation.lengths import length_plot_png, length_table

    table = length_table([10, 20], [0, 1], [12, 18], [0, 1])
    a, b = length_plot_png(table, "t"), length_plot_png(table, "t")
    assert a[:8] == b"\x89PNG\r\n\x1a\n" and a == b
    assert b"Software" not in a and b"Creation" not in a
    assert length_plot_png(length_table([10, 30], [0, 1], [12, 18], [0, 1]), "t") != a


# -- the eval stage on a UM-CVAE workspace ---------------------------------------------------------

def test_eval_stage_records_every_metric_and_setting(umcvae_ws: Path):
    from stages.evaluation.recognition import recognizer_digest

    ws = Workspace.open(umcvae_ws)
    out = ws.read_outputs("eval_umcvae_humanact12")["*"]
    m = out["metrics"]
    assert set(m) == {"model", "dataset", "evaluator", "protocol", "metrics", "length_analysis"}
    recognizer = ws.read_outputs("recognizer_humanact12")["*"]
    assert m["evaluator"]["digest"] == recognizer_digest(recognizer)
    assert m["evaluator"]["stage"] == "recognizer_humanact12" and m["evaluator"]["hidden_init"] == "zeros"
    assert m["model"]["stage"] == "umcvae_humanact12" and m["model"]["kind"] == "umcvae"
    assert len(m["model"]["digest"]) == 64
    p = m["protocol"]
    assert p["seeds"] == SEEDS and p["seed_values"] == [0, 1] and p["split"] == "train"
    assert (p["diversity_pairs"], p["multimodality_pairs"], p["num_seq_max"]) == (200, 20, 3000)
    assert p["mmd_variants"] == ["sa_gcn", "dsag_mugl"] and p["mmd_modes"] == ["a", "s"]
    assert p["mmd_settings_seed0"]["sa_gcn"]["a"]["rng"] == 0  # the subsampling seed, not "caller Generator"
    assert p["generated_counts_seed0"] == m["dataset"]["counts"]  # ACTOR: one generated per real clip
    met = m["metrics"]
    for key in ("accuracy", "fid", "diversity", "multimodality"):
        for summary in (met[key], met["gt"][key]):
            assert summary["n"] == SEEDS and len(summary["values"]) == SEEDS
            assert {"mean", "std", "actor_interval", "ci95", "t2m_interval"} <= set(summary)
            assert summary["actor_interval"] == pytest.approx(1.96 * np.var(summary["values"]))
    assert set(met["mmd"]) == {"sa_gcn", "dsag_mugl"} and all(set(v) == {"a", "s"} for v in met["mmd"].values())
    assert met["mmd"]["sa_gcn"]["a"]["n"] == SEEDS  # classes with 2 clips exist in this set
    assert met["gt"]["fid"]["mean"] == pytest.approx(0.0, abs=1e-4)  # "zeros" hidden init: gt2 = gt
    # the recognizer trained on these real shards classifies them well above chance
    chance = 1.0 / len(m["dataset"]["counts"])
    assert met["gt"]["accuracy"]["mean"] > 2 * chance
    rows = m["length_analysis"]["classes"]
    assert [r["class_id"] for r in rows] == sorted(int(c) for c in m["dataset"]["counts"])
    assert all(r["generated_mean"] == m["model"]["config"]["num_frames"] for r in rows)  # UM-CVAE's fixed T
    png = out["length_plot_png"]
    assert png.dtype == np.uint8 and bytes(png[:4]) == b"\x89PNG"


def test_eval_stage_skips_placeholders_with_a_notice(umcvae_ws: Path, capsys):
    from pipeline import Notice
    from stages.steps.action_evaluation import ActionEvalParams, evaluate_stage

    from stages.steps.action_training import untrained

    ws = Workspace.open(umcvae_ws)
    assert dict(ws.read_outputs("eval_umcvae_babel")) == {}  # BABEL is not configured: nothing to do
    assert ws.stage_note("eval_umcvae_babel") == "nothing to do (sources amass, babel not configured)"
    model = {"*": ws.read_outputs("umcvae_humanact12")["*"]}
    test_only = {"*": {"manifest": {"samples": {"test": 3}, "dataset": {"view": "actor_babel"}}}}
    with warnings.catch_warnings(record=True):  # a view with no training split: a placeholder
        warnings.simplefilter("always")
        placeholder = {"*": untrained(test_only, "recognizer")}
    shard_set = {"*": ws.read_outputs("actor_humanact12_shard_set")["*"]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = evaluate_stage(model, placeholder, {}, shard_set, ActionEvalParams(seeds=1),
                             model_stage="umcvae_humanact12", recognizer_stage="recognizer_babel")
    assert any(issubclass(w.category, Notice) and "recognizer stage 'recognizer_babel'" in str(w.message)
               for w in caught)
    assert out["metrics"]["skipped"].startswith("recognizer stage 'recognizer_babel' trained nothing")
    assert out["metrics"]["dataset"] == {"view": "actor_humanact12"}


def test_eval_stage_rebuild_gives_identical_bytes(umcvae_ws: Path):
    from pipeline.codec import encode
    from stages.steps.action_evaluation import ActionEvalParams, evaluate_stage

    ws = Workspace.open(umcvae_ws)
    inputs = {"shards": dict(ws.read_outputs("actor_humanact12_shards").items()),
              "shard_set": {"*": ws.read_outputs("actor_humanact12_shard_set")["*"]},
              "model": {"*": ws.read_outputs("umcvae_humanact12")["*"]},
              "recognizer": {"*": ws.read_outputs("recognizer_humanact12")["*"]}}
    again = evaluate_stage(**inputs, params=ActionEvalParams(seeds=SEEDS), model_stage="umcvae_humanact12",
                           recognizer_stage="recognizer_humanact12")
    stored = ws.read_outputs("eval_umcvae_humanact12")["*"]
    assert encode(again)[0] == encode(stored)[0]


# -- DSAG ----------------------------------------------------------------------------------------------

def test_eval_dsag_stage_on_ntu_xpose(tmp_path_factory):
    root = build_workspace(tmp_path_factory.getbasetemp() / "eval_dsag_ws", DSAG_TOML,
                           ["--sources", "expose", "--clips", "12", "--seed", "3"])
    m = Workspace.open(root).read_outputs("eval_dsag_ntu")["*"]["metrics"]
    assert m["model"]["kind"] == "dsag" and m["dataset"]["view"] == "dsag"
    assert m["evaluator"]["stage"] == "recognizer_ntu"
    assert m["metrics"]["accuracy"]["n"] == SEEDS and np.isfinite(m["metrics"]["fid"]["mean"])
    rows = m["length_analysis"]["classes"]
    assert rows and all(1 <= r["generated_mean"] <= 64 and r["real_mean"] >= 1 for r in rows)
    assert set(m["protocol"]["two_person_classes"]) <= {r["class_id"] for r in rows}
    # HumanAct12-Xpose is not configured: its eval stage has nothing to do (no record, no failure)
    assert dict(Workspace.open(root).read_outputs("eval_dsag_humanact12")) == {}
    manifest = Workspace.open(root).manifest(readonly=True)
    try:
        assert manifest.stage_notes()["eval_dsag_humanact12"] == \
            "nothing to do (source expose_humanact12 not configured)"
    finally:
        manifest.close()


def test_generation_seeds_differ_per_class_and_repetition():
    from stages.evaluation.action_protocol import class_seed

    seeds = {class_seed(r, c) for r in range(20) for c in range(12)}
    assert len(seeds) == 240 and class_seed(3, 4) == class_seed(3, 4)


def test_unknown_protocol_settings_are_refused_up_front(tmp_path: Path):
    from stages.evaluation.action_protocol import EvaluationError, ProtocolParams, run_protocol

    for bad, word in ((ProtocolParams(mmd_variants=("sa_gcn", "nope")), "mmd_variants"),
                      (ProtocolParams(mmd_modes=("x",)), "mmd_modes"),
                      (ProtocolParams(normalise="metres"), "normalise")):
        with pytest.raises(EvaluationError, match=word):
            run_protocol(tmp_path / "model.pt", {}, tmp_path / "shards", bad)


def test_eval_stage_skips_a_split_of_one_clip(umcvae_ws: Path, monkeypatch):
    from stages.evaluation import action_protocol
    from stages.steps.action_evaluation import ActionEvalParams, evaluate_stage

    real_read = action_protocol.read_real

    def one_clip(folder, split):
        view, real, names = real_read(folder, split)
        return view, action_protocol.MotionSet(real.joints[:1], real.labels[:1], real.lengths[:1], real.valid[:1],
                                               real.keys[:1]), names

    monkeypatch.setattr(action_protocol, "read_real", one_clip)
    ws = Workspace.open(umcvae_ws)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        out = evaluate_stage(shards=dict(ws.read_outputs("actor_humanact12_shards").items()),
                             shard_set={"*": ws.read_outputs("actor_humanact12_shard_set")["*"]},
                             model={"*": ws.read_outputs("umcvae_humanact12")["*"]},
                             recognizer={"*": ws.read_outputs("recognizer_humanact12")["*"]},
                             params=ActionEvalParams(seeds=1), model_stage="umcvae_humanact12",
                             recognizer_stage="recognizer_humanact12")
    assert "1 real clip(s)" in out["metrics"]["skipped"] and "at least 2" in out["metrics"]["skipped"]
