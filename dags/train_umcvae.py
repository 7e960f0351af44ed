"""UM-CVAE trained from our shards: the sources DAG's ``actor_humanact12`` and ``actor_uestc`` views
-> ``umcvae_humanact12`` / ``umcvae_uestc`` (stages/action_train_stages.py; docs/training.md).

``[params.umcvae_humanact12]`` / ``[params.umcvae_uestc]``: preset, max_steps, batch_size, seed,
lambda_kl (1e-5 HumanAct12, 1e-6 UESTC as the seed papers).
"""

from dags import sources
from pipeline import Dag, Input
from stages import action_train_stages as ats
from stages.declare import declare
from stages.train_stages import CHECKPOINT


def _trainer(name: str, view: str):
    return declare(__name__, ats.train_umcvae_stage, name, version="1",
                   inputs={"shards": Input(f"{view}_shards"), "shard_set": Input(f"{view}_shard_set")},
                   params=ats.UMCVAETrainParams, output=CHECKPOINT, granularity="global")


umcvae_humanact12 = _trainer("umcvae_humanact12", "actor_humanact12")
umcvae_uestc = _trainer("umcvae_uestc", "actor_uestc")

dag = Dag("train_umcvae", sources=list(sources.dag.sources.values()),
          stages=[*sources.dag.stages, umcvae_humanact12, umcvae_uestc],
          description="UM-CVAE on HumanAct12 and UESTC (ACTOR representation shards)")
