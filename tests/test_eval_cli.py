"""``motionpipe eval``: workspace stages or files, every setting in the JSON, identical bytes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_eval_action import SEEDS, umcvae_workspace

from pipeline.cli import main
from pipeline.workspace import Workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    return umcvae_workspace(tmp_path_factory)


def _eval(ws: Path, *args: str) -> int:
    return main(["-C", str(ws), "eval", *args])


def test_eval_writes_every_setting_and_identical_bytes(ws: Path, tmp_path: Path, capsys):
    a, b, plot = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "len.png"
    assert _eval(ws, "umcvae_humanact12", "--seeds", str(SEEDS), "-o", str(a), "--length-plot", str(plot)) == 0
    assert "accuracy" in capsys.readouterr().out
    assert _eval(ws, "umcvae_humanact12", "--seeds", str(SEEDS), "-o", str(b)) == 0
    assert a.read_bytes() == b.read_bytes()
    text = a.read_text()
    out = json.loads(text)
    assert text == json.dumps(out, sort_keys=True, indent=2) + "\n"
    assert out["model"]["stage"] == "umcvae_humanact12" and len(out["model"]["digest"]) == 64
    assert out["dataset"]["view"] == "actor_humanact12" and out["dataset"]["split"] == "train"
    assert out["dataset"]["source"] == {"stage": "actor_humanact12_shards"}
    assert out["evaluator"]["stage"] == "recognizer_humanact12" and len(out["evaluator"]["digest"]) == 64
    p = out["protocol"]
    for key in ("seeds", "seed_values", "per_class", "num_seq_max", "diversity_pairs", "multimodality_pairs",
                "mmd_variants", "mmd_modes", "mmd_per_class", "frames", "normalise", "generation_seed",
                "draw_seed", "real_crop", "second_person"):
        assert key in p, key
    assert p["seeds"] == SEEDS
    assert set(out["metrics"]["mmd"]) == {"sa_gcn", "dsag_mugl"}
    assert plot.read_bytes()[:4] == b"\x89PNG"
    # the same numbers as the DAG's eval stage (same settings: seeds = 2 in the toml)
    stage = Workspace.open(ws).read_outputs("eval_umcvae_humanact12")["*"]["metrics"]
    assert out["metrics"] == stage["metrics"] and out["protocol"] == stage["protocol"]
    # a different seed count changes the recorded settings and the values
    c = tmp_path / "c.json"
    assert _eval(ws, "umcvae_humanact12", "--seeds", "1", "--per-class", "2", "-o", str(c)) == 0
    one = json.loads(c.read_text())
    assert one["protocol"]["seeds"] == 1 and one["protocol"]["per_class"] == 2
    assert set(one["protocol"]["generated_counts_seed0"].values()) == {2}


def test_eval_from_files_gives_the_workspace_numbers(ws: Path, tmp_path: Path):
    from stages.training.records import checkpoint_from_record

    record = Workspace.open(ws).read_outputs("umcvae_humanact12")["*"]
    ckpt = checkpoint_from_record(record, tmp_path / "model.pt")
    assert main(["-C", str(ws), "export", "shards", "--view", "actor_humanact12", "--out", str(tmp_path / "sh")]) == 0
    ref, rec = tmp_path / "ref.json", tmp_path / "recognizer.rec"
    assert _eval(ws, "umcvae_humanact12", "--seeds", "1", "--save-evaluator", str(rec), "-o", str(ref)) == 0
    out = tmp_path / "file.json"
    assert main(["eval", str(ckpt), "--dataset", str(tmp_path / "sh"), "--evaluator", str(rec), "--seeds", "1",
                 "-o", str(out)]) == 0  # no workspace needed
    a, b = json.loads(ref.read_text()), json.loads(out.read_text())
    assert b["model"]["file"] == str(ckpt) and b["evaluator"]["file"] == str(rec)
    assert b["evaluator"]["digest"] == a["evaluator"]["digest"]
    assert b["metrics"] == a["metrics"]


def test_eval_errors_name_the_stage_and_what_to_run(ws: Path, tmp_path: Path, capsys):
    out = str(tmp_path / "m.json")
    assert _eval(ws, "umcvae_nope", "-o", out) == 2
    err = capsys.readouterr().err
    assert "'umcvae_nope'" in err and "motionpipe run --dag train_umcvae" in err
    assert _eval(ws, "umcvae_babel", "-o", out) == 2  # BABEL is not configured: the stage says why
    assert "'umcvae_babel': nothing to do (sources amass, babel not configured)" in capsys.readouterr().err
    assert _eval(ws, "umcvae_humanact12", "--evaluator", "recognizer_missing", "-o", out) == 2
    assert "'recognizer_missing'" in capsys.readouterr().err
    assert _eval(ws, "umcvae_humanact12", "--dataset", "dsag", "--evaluator", "recognizer_humanact12", "-o", out) == 2
    assert "dsag_shard" in capsys.readouterr().err
    from stages.training.records import checkpoint_from_record

    ckpt = checkpoint_from_record(Workspace.open(ws).read_outputs("umcvae_humanact12")["*"], tmp_path / "m.pt")
    assert main(["eval", str(ckpt), "-o", out]) == 2
    assert "pass --dataset" in capsys.readouterr().err
    assert not Path(out).exists()
