"""Code digests of family instances cover the code they run, not the DAG module that instantiates
them: adding an evaluation stage to a training DAG's file must not retrain its models."""

from dataclasses import dataclass
from typing import Callable

from pipeline.keys import stage_code_digest
from pipeline.family import code_modules


def test_trainer_digest_leaves_out_the_dag_module_and_its_eval_stages():
    from dags import train_umcvae

    files = stage_code_digest(train_umcvae.umcvae_humanact12).files
    assert "stages/steps/action_training.py" in files
    assert "dags/train_umcvae.py" not in files
    assert not any(f.startswith("stages/evaluation/") for f in files)


def test_eval_stage_digest_covers_the_evaluation_code():
    from dags import train_umcvae

    files = stage_code_digest(train_umcvae.eval_umcvae_humanact12).files
    assert "stages/steps/action_evaluation.py" in files


def test_a_views_build_function_in_a_dag_module_is_covered():
    from dags import train_t2mgpt

    files = stage_code_digest(train_t2mgpt.dag.stage_map["t2m_codes_samples"]).files
    assert "dags/views.py" in files and "stages/steps/shards.py" in files


@dataclass(frozen=True)
class _Holder:
    build: Callable


def test_code_modules_follow_bound_callables_but_not_installed_libraries():
    import json

    from stages.shards import format as shard_format

    holder = _Holder(build=shard_format.encode_sample)

    def run(*, holder, dump):
        return holder.build, dump

    run.__module__ = "stages.shards.views"  # as if defined in the project (this test file has its own root)
    assert code_modules(run, {"holder": holder, "dump": json.dumps}) == ("stages.shards.format", "stages.shards.views")
