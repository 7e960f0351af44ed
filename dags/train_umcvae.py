"""UM-CVAE trained from our shards: the sources DAG's ``actor_humanact12``, ``actor_uestc`` and
``actor_babel`` views -> ``umcvae_humanact12`` / ``umcvae_uestc`` / ``umcvae_babel``
(stages/action_train_stages.py; docs/training.md). BABEL-60: ``[params.babel_segments] subset =
"babel60"``.

``[params.umcvae_*]``: preset, max_steps, batch_size, seed, lambda_kl (1e-5 HumanAct12, 1e-6 UESTC
and BABEL, as the seed papers).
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
umcvae_babel = _trainer("umcvae_babel", "actor_babel")

dag = Dag("train_umcvae", sources=list(sources.dag.sources.values()),
          stages=[*sources.dag.stages, umcvae_humanact12, umcvae_uestc, umcvae_babel],
          description="UM-CVAE on HumanAct12, UESTC and BABEL (ACTOR representation shards)")
