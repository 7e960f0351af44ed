"""Shared fixtures: toy workspaces copied to a temp folder and driven through the real CLI."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

TOY = Path(__file__).parent / "toyproject"
REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"


class ToyWorkspace:
    """A copy of tests/toyproject with N generated clips, run through ``python -m pipeline``."""

    def __init__(self, root: Path, n_clips: int = 6):
        self.root = root
        shutil.copytree(TOY, root)
        (root / "raw").mkdir()
        (root / "meta").mkdir()
        for i in range(n_clips):
            self.write_clip(f"c{i}", " ".join(str(i + k) for k in range(4)))
            self.write_meta(f"c{i}", f"label{i % 2}")

    # -- files -----------------------------------------------------------------------
    def write_clip(self, clip: str, text: str) -> None:
        (self.root / "raw" / f"{clip}.txt").write_text(text + "\n")

    def write_meta(self, clip: str, label: str) -> None:
        (self.root / "meta" / f"{clip}.json").write_text(json.dumps({"label": label}))

    def edit(self, rel: str, old: str, new: str) -> None:
        path = self.root / rel
        text = path.read_text()
        assert old in text, f"{old!r} not in {rel}"
        path.write_text(text.replace(old, new))

    def append(self, rel: str, text: str) -> None:
        with open(self.root / rel, "a") as f:
            f.write(text)

    def set_params(self, text: str) -> None:
        self.append("pipeline.toml", "\n" + text + "\n")

    # -- commands --------------------------------------------------------------------
    def cli(self, *args: str, check: bool = True, env: dict | None = None,
            timeout: float = 120) -> subprocess.CompletedProcess:
        full_env = {**os.environ, **(env or {})}
        proc = subprocess.run([sys.executable, "-m", "pipeline", "-C", str(self.root), *args],
                              capture_output=True, text=True, env=full_env, timeout=timeout, cwd=REPO)
        if check and proc.returncode != 0:
            raise AssertionError(f"motionpipe {' '.join(args)} exited {proc.returncode}\n"
                                 f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
        return proc

    def run(self, *args: str, **kw) -> subprocess.CompletedProcess:
        return self.cli("run", *args, **kw)

    def popen(self, *args: str, env: dict | None = None) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "pipeline", "-C", str(self.root), *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, **(env or {})}, cwd=REPO)

    # -- manifest --------------------------------------------------------------------
    def db(self) -> sqlite3.Connection:
        return sqlite3.connect(self.root / ".motionpipe" / "manifest.sqlite")

    def last_run(self) -> int:
        with self.db() as db:
            return db.execute("SELECT MAX(run_id) FROM runs").fetchone()[0]

    def executed(self, run_id: int | None = None) -> set[tuple[str, str]]:
        """(stage, unit) pairs whose action was executed in a run (default: the last)."""
        run_id = run_id or self.last_run()
        with self.db() as db:
            return set(db.execute("SELECT stage, unit FROM actions WHERE run_id=?", (run_id,)))

    def outputs(self) -> dict[tuple[str, str], str]:
        with self.db() as db:
            return {(s, c): d for s, c, d in db.execute("SELECT stage, clip, digest FROM outputs")}

    def content(self) -> dict:
        return manifest_content(self.root)

    def blob(self, digest: str) -> Path:
        return self.root / ".motionpipe" / "cas" / digest[:2] / digest

    def plan(self, *args: str) -> list[dict]:
        return json.loads(self.cli("plan", "--json", *args).stdout)


def manifest_content(root: Path) -> dict:
    """The sorted content rows of the manifest of the workspace at ``root`` (for parity checks)."""
    from pipeline.manifest import Manifest

    m = Manifest(root / ".motionpipe" / "manifest.sqlite", readonly=True)
    try:
        return m.dump_content()
    finally:
        m.close()


@pytest.fixture
def toy(tmp_path: Path) -> ToyWorkspace:
    return ToyWorkspace(tmp_path / "ws")


@pytest.fixture
def make_toy(tmp_path: Path):
    def make(name: str = "ws", n_clips: int = 6) -> ToyWorkspace:
        return ToyWorkspace(tmp_path / name, n_clips)

    return make


def motionpipe(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``python -m pipeline ARGS`` from the repository root; raises with its output when it fails."""
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, cwd=REPO)
    if check and out.returncode != 0:
        raise AssertionError(f"motionpipe {' '.join(args)}: {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


# -- test tiers ------------------------------------------------------------------------------------
# `make test` runs everything; `make check` runs `pytest -m "not slow"`: the engine, schemas, readers
# and features, in about 3 minutes on 2 cores (docs/environment.md). Every test module is named in
# exactly one of the two tables below (tests/test_test_tiers.py fails otherwise); the hook marks the
# modules of FULL_ONLY, and the single tests of SLOW_TESTS, `slow`. A test file may also mark a test
# `@pytest.mark.slow` itself. The tiers were decided from `pytest --durations=0` of the whole suite.
FAST = frozenset({
    # engine
    "test_units.py", "test_cli.py", "test_code_digest_cache.py", "test_family_code_digest.py", "test_families.py",
    "test_layers.py", "test_command_table.py",
    "test_expand_generators.py", "test_incremental.py", "test_paths.py", "test_read_outputs.py",
    "test_regroup.py", "test_notices_and_log_volume.py", "test_fsspec_store.py", "test_lock.py",
    "test_test_tiers.py",
    # schemas
    "test_rotations.py", "test_skeletons.py", "test_resample.py",
    # readers
    "test_amass.py", "test_babel.py", "test_body_model_files.py", "test_body_models.py",
    "test_expose_reader.py", "test_h36m.py", "test_h36m_fuzz.py", "test_h36m_positions.py",
    "test_humanact12_uestc.py", "test_humanml3d_source.py", "test_ntu.py", "test_datasets.py",
    # features
    "test_hml263.py", "test_shard_format.py", "test_shard_views.py", "test_eval_metrics.py",
    "test_eval_mmd.py", "test_xpose_fingers.py", "test_xpose_smoothing.py", "test_xpose_trajectory.py",
    "test_xpose_pairing.py", "test_xpose_frames.py", "test_xpose_layout.py",
})
FULL_ONLY = {  # module -> why it is not in `make check`
    "test_action_train_dags.py": "trains UM-CVAE and DSAG through their DAGs",
    "test_dsag_model.py": "trains DSAG",
    "test_umcvae.py": "trains UM-CVAE",
    "test_t2mgpt_training.py": "trains T2M-GPT",
    "test_train_t2mgpt_dag.py": "trains T2M-GPT through its DAG",
    "test_t2mgpt_models.py": "T2M-GPT models and checkpoints",
    "test_text_encoders.py": "caption encoders for training",
    "test_eval_recognizer.py": "trains the action recognizer",
    "test_eval_action.py": "evaluation DAGs on trained models",
    "test_eval_t2m.py": "evaluation DAGs on trained models",
    "test_eval_cli.py": "evaluation of trained stages",
    "test_t2m_official.py": "released-size evaluator checkpoints",
    "test_report.py": "report of a workspace built through every DAG",
    "test_report_browser.py": "headless Chromium",
    "test_preview.py": "rendering and the preview DAG",
    "test_s3_store.py": "a local S3 server (moto)",
    "test_dask_executor.py": "a Dask cluster",
    "test_amass_release.py": "release-size synthetic data",
    "test_ntu_release.py": "release-size synthetic data",
    "test_synth_release.py": "release-size synthetic data",
    "test_xpose_release.py": "release-size synthetic data and the ntu_xpose DAG",
    "test_demo.py": "the whole demo chain",
    "test_single_source_workspaces.py": "the `all` DAG, once per dataset",
    "test_humanml3d_dag.py": "the humanml3d DAG end to end",
    "test_shards_dag.py": "DAG builds of shard sets",
    "test_sources_dag_amass_babel_hml.py": "the sources DAG end to end",
    "test_xpose_dag.py": "the Xpose DAGs end to end",
    "test_xpose_cli.py": "Xpose commands end to end",
    "test_xpose_synth.py": "synthetic Xpose datasets",
    "test_dataset_cli.py": "synth, convert and the sources DAG through the CLI",
    "test_actor_pickle_export.py": "exports of DAG-built shards",
    "test_hml3d_export.py": "HumanML3D exports",
    "test_shard_torch.py": "PyTorch datasets over shard sets",
    "test_dsag_labels.py": "the DSAG h5 export of a DAG build",
    "test_faults.py": "SIGKILLed runs, dying workers and process pools of toy runs",
    "test_determinism.py": "every toy build twice (executors, batch sizes) and the demo DAG",
    "test_union_ports.py": "several toy runs per test",
    "test_partial_sources.py": "several toy runs per test",
    "test_test_hygiene.py": "collects test files in subprocesses, parses every test file",
    "test_add_a_dataset.py": "copies the project and runs synth, convert, inspect and a DAG through the CLI",
}
SLOW_TESTS = {  # "module::test" in a FAST module -> why it is not in `make check`
    "test_amass.py::test_synth_amass_covers_the_release_variants_and_reads_back": "synthesises AMASS",
    "test_amass.py::test_synth_amass_is_byte_deterministic_whatever_the_clock": "synthesises AMASS twice",
    "test_cli.py::test_demo_workspace_runs_then_is_a_noop": "runs the demo workspace twice",
    "test_cli.py::test_explain_reaches_the_source_file_bytes": "toy runs",
    "test_cli.py::test_gc_drops_only_unreferenced_blobs": "toy runs",
    "test_cli.py::test_gc_names_stages_the_dag_dropped_and_frees_them_only_when_asked": "toy runs",
    "test_cli.py::test_malformed_config_gives_one_line_naming_the_key": "one CLI process per case",
    "test_cli.py::test_manifest_of_another_schema_version_is_refused": "toy runs",
    "test_cli.py::test_params_of_another_dags_stages_are_allowed": "toy runs",
    "test_cli.py::test_plan_json_lists_stage_clip_reason": "toy runs",
    "test_expand_generators.py::test_generator_children_are_stored_one_at_a_time_with_dict_bytes": "toy runs",
    "test_h36m.py::test_convert_cli_h36m_expmap": "the convert command",
    "test_humanact12_uestc.py::test_uestc_full_real_name_list_drops_1600": "25,600 real names",
    "test_incremental.py::test_new_and_removed_clips": "toy runs",
    "test_incremental.py::test_output_missing_is_rebuilt": "toy runs",
    "test_incremental.py::test_source_change_reason_and_clip_filter": "toy runs",
    "test_notices_and_log_volume.py::test_notices_past_the_first_few_are_counted_and_all_are_kept": "toy runs",
    "test_ntu.py::test_fuzz_real_file_raises_only_ntu_format_error": "fuzzing",
    "test_regroup.py::test_verify_rebuild_recomputes_a_sample_and_catches_different_bytes": "toy runs",
    "test_fsspec_store.py::test_memory_store_with_dask_threads": "a Dask scheduler",
    "test_xpose_fingers.py::test_body_and_padded_frames_untouched": "optimises every clip",
    "test_regroup.py::test_clip_stage_runs_once_per_group_and_only_changed_groups_rerun": "toy runs",
    "test_rotations.py::test_import_does_not_import_torch": "a fresh interpreter",
    "test_xpose_fingers.py::test_paper_agrees_with_closed": "optimises every clip twice",
    "test_xpose_smoothing.py::test_closed_reproduces_oracle_with_batch_of_100": "100 clips",
    "test_xpose_smoothing.py::test_no_divergence_for_any_clip_count": "many clip counts",
    "test_xpose_smoothing.py::test_released_matches_oracle": "the whole oracle",
    "test_families.py::test_two_instances_of_one_family_run_in_workers_and_rerun_alone_when_their_binding_changes":
        "toy runs with the serial and process executors",
}


def pytest_ignore_collect(collection_path, config):
    """``make check`` (``-m "not slow"``) does not even import the full-tier modules (their imports
    are half of its collection time)."""
    if config.getoption("markexpr", "") == "not slow" and collection_path.name in FULL_ONLY \
            and collection_path.parent == Path(__file__).resolve().parent:
        return True
    return None


def pytest_collection_modifyitems(config, items):
    tests = Path(__file__).resolve().parent
    for item in items:
        path = Path(item.path)
        if path.parent != tests:
            continue
        name = getattr(item, "originalname", item.name)
        if path.name in FULL_ONLY or f"{path.name}::{name}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
