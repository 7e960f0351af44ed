"""The `all` DAG on a workspace that configures only the datasets a user has: each runs to exit 0,
the stages of its datasets do their work, and every other stage has nothing to do and says which
source is not configured (none is quarantined). One synthetic generation of every source serves
all workspaces; training and evaluation run a few steps."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLIPS = 8

# case -> ({source: path under the generated raw folder}, stages that must work, stages that must
# have nothing to do). Paths are those of `motionpipe synth` (and its xpose set).
UESTC = {s: "uestc" for s in ("uestc", "uestc_names", "uestc_frames", "uestc_classes")}
HML_INDEX = {"hml_index": "humanml3d", "hml_texts": "humanml3d", "hml_splits_files": "humanml3d"}
CASES: dict[str, tuple[dict[str, str], set[str], set[str]]] = {
    "ntu": ({"ntu": "ntu"},
            {"ntu_clip", "preview_ntu"},
            {"ntu_xpose_sequence", "humanact12_clip", "amass_clips", "hml_stats", "t2mgpt_vq", "umcvae_uestc"}),
    "humanact12": ({"humanact12": "humanact12", "humanact12_actor": "HumanAct12Poses"},
                   {"humanact12_clip", "humanact12_mapped", "preview_humanact12", "humanact12_actor_clips",
                    "actor_humanact12_shard_set", "umcvae_humanact12", "recognizer_humanact12",
                    "eval_umcvae_humanact12"},
                   {"hml_crops", "hml_stats", "t2mgpt_gpt", "ha12_xpose_sequence", "ntu_clip", "uestc_clips"}),
    "uestc": (UESTC,
              {"uestc_clips", "preview_uestc", "actor_uestc_shard_set", "umcvae_uestc", "eval_umcvae_uestc"},
              {"humanact12_actor_clips", "actor_humanact12_shard_set", "ntu_clip", "hml_stats"}),
    "amass": ({"amass": "amass"},
              {"amass_clips", "hml_pose_data"},
              {"babel_annotations", "hml_crops", "hml_stats", "t2mgpt_vq", "umcvae_babel"}),
    "amass+babel": ({"amass": "amass", "babel": "babel/babel_v1.0_release", "babel_labels": "babel"},
                    {"amass_clips", "babel_index", "babel_segments", "preview_babel", "actor_babel_shard_set",
                     "umcvae_babel", "eval_umcvae_babel"},
                    {"hml_crops", "hml_stats", "t2mgpt_vq", "ntu_clip"}),
    "amass+humanact12+hml3d": ({"amass": "amass", "humanact12": "humanact12", **HML_INDEX},
                               {"amass_clips", "hml_crops", "hml_mirror", "humanml3d_joints", "hml_features",
                                "hml_stats", "hml_stats_t2m", "hml263_shard_set", "t2mgpt_vq", "t2mgpt_gpt",
                                "t2m_evaluator", "eval_t2mgpt_vq", "eval_t2mgpt"},
                               {"babel_segments", "umcvae_humanact12", "ntu_clip", "uestc_clips"}),
    "h36m": ({"h36m_expmap": "h36m/dataset", "h36m_d3": "h36m", "h36m_videopose3d": "h36m"},
             {"h36m_expmap_clip", "h36m_d3_clip", "h36m_videopose3d_clips", "h36m17", "h36m_ltd22"},
             {"ntu_clip", "amass_clips", "hml_stats", "t2mgpt_vq"}),
    "xpose": ({"ntu": "xpose/ntu", "expose": "xpose/expose", "expose_h5": "xpose/expose_h5",
               "humanact12": "xpose/humanact12", "expose_humanact12": "xpose/expose_humanact12"},
              {"ntu_xpose_sequence", "ntu_xpose_refined", "dsag_shard_set", "dsag_ntu", "eval_dsag_ntu",
               "ha12_xpose_refined", "dsag_ha12_shard_set", "dsag_humanact12", "eval_dsag_humanact12"},
              {"hml_stats", "t2mgpt_vq", "umcvae_humanact12", "uestc_clips", "amass_clips"}),
}


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    """Every synthetic source, once."""
    from stages.datasets.catalogue import synth_names, synthesize
    from stages.synth.xpose_dataset import synth_xpose

    root = tmp_path_factory.mktemp("single_source") / "raw"
    synthesize(root, synth_names(), CLIPS, 0)
    synth_xpose(root / "xpose", CLIPS, 1)
    return root


def small_params() -> str:
    """The demo's training/evaluation tables, with a few steps and one seed."""
    from dags.all import short_params
    from pipeline.scaffold import params_tables

    return params_tables(short_params(3))


def workspace(root: Path, raw: Path, sources: dict[str, str]) -> Path:
    root.mkdir()
    lines = ['[store]\npath = ".motionpipe"\n[executor]\nkind = "serial"\n[run]\ndag = "all"\n']
    lines += [f'[sources.{name}]\npath = "{raw / rel}"\n' for name, rel in sorted(sources.items())]
    (root / "pipeline.toml").write_text("".join(lines) + small_params())
    return root


def motionpipe(ws: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", "-C", str(ws), *args], capture_output=True,
                          text=True, cwd=REPO, timeout=900)


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_a_workspace_with_only_some_sources_runs_all_cleanly(case, raw, tmp_path):
    sources, working, idle = CASES[case]
    ws = workspace(tmp_path / "ws", raw, sources)
    run = motionpipe(ws, "run")
    assert run.returncode == 0, f"{case}: exit {run.returncode}\n{run.stdout}\n{run.stderr[-3000:]}"
    assert "FAILED" not in run.stdout and "quarantined" not in run.stdout

    stages = {s["stage"]: s for s in json.loads(motionpipe(ws, "status", "--json").stdout)["stages"]}
    did_work = {name for name, s in stages.items() if s["outputs"]}
    noted = {name: s["note"] for name, s in stages.items() if s.get("note")}
    assert working <= did_work, f"{case}: {sorted(working - did_work)} did no work"
    assert idle <= set(noted), f"{case}: {sorted(idle - set(noted))} did not report nothing to do"
    assert all(note.startswith("nothing to do (source") and note.endswith(" not configured)")
               for note in noted.values())
    assert all(s["quarantined"] == 0 for s in stages.values())
    for name in idle:  # the reason names a source this workspace does not configure
        missing = noted[name].split("(", 1)[1].split(" not configured")[0].split(" ", 1)[1].split(", ")
        assert not set(missing) & set(sources), f"{case}: {name}: {noted[name]}"

    from dags.all import dag  # every stage of `all` either worked, ran on nothing, or said why not
    silent = [st.name for st in dag.stages if st.name not in stages]
    assert silent == [], f"{case}: no record of {silent}"

    plan = motionpipe(ws, "plan")
    assert plan.returncode == 0 and "everything is up to date" in plan.stdout
    for name in idle:
        assert f"{name}: {noted[name]}" in plan.stdout


@pytest.mark.parametrize("dag", ["sources", "humanml3d", "ntu_xpose", "humanact12_xpose", "train_t2mgpt",
                                 "train_umcvae", "train_dsag"])
def test_every_named_dag_runs_on_a_workspace_of_one_dataset(dag, raw, tmp_path):
    """Each DAG the README names follows the same rule (the `sources` DAG once refused to start
    without [sources.humanact12]); H3.6M feeds none but `sources`, so most stages are idle."""
    ws = workspace(tmp_path / "ws", raw, {"h36m_expmap": "h36m/dataset"})
    run = motionpipe(ws, "run", "--dag", dag)
    assert run.returncode == 0, f"{dag}: exit {run.returncode}\n{run.stdout}\n{run.stderr[-3000:]}"
    assert "FAILED" not in run.stdout
    assert "nothing to do (source" in run.stdout
    assert "h36m_expmap_clip" not in run.stdout  # never idle: it works (sources) or is not in the DAG
    if dag == "sources":
        # h36m_expmap_clip, h36m17 and h36m_ltd22 per clip; body_model, amass_body_models, hml_splits
        # and babel_label_index on their supplementary sources' empty sets
        assert run.stdout.startswith(f"run 1: {3 * CLIPS + 4} executed\n")
