"""UM-CVAE trained from our shards: the sources DAG's ``actor_humanact12``, ``actor_uestc`` and
``actor_babel`` views -> ``umcvae_humanact12`` / ``umcvae_uestc`` / ``umcvae_babel``
(stages/action_train_stages.py; docs/training.md). BABEL-60: ``[params.babel_segments] subset =
"babel60"``.

``[params.umcvae_*]``: preset, max_steps, batch_size, seed, lambda_kl (1e-5 HumanAct12, 1e-6 UESTC
and BABEL, as the seed papers).

Evaluation: ``recognizer_humanact12`` / ``recognizer_uestc`` / ``recognizer_babel`` train the GRU
feature extractor on each view's real shards, and ``eval_umcvae_<dataset>`` runs the action protocol
(20 seeds for a paper-preset model, 3 for tiny, unless ``seeds`` is set) on the trained model
(``stages/evaluation/eval_stages.py``; ``[params.eval_umcvae_*]``, ``[params.recognizer_*]``).
"""

from dags import sources
from pipeline import Dag, Input
from stages import action_train_stages as ats
from stages.declare import declare
from stages.evaluation.eval_stages import declare_eval, declare_recognizer
from schemas.training import CHECKPOINT


def _trainer(name: str, view: str):
    return declare(__name__, ats.train_umcvae_stage, name, version="1",
                   inputs={"shards": Input(f"{view}_shards"), "shard_set": Input(f"{view}_shard_set")},
                   params=ats.UMCVAETrainParams, output=CHECKPOINT, granularity="global")


umcvae_humanact12 = _trainer("umcvae_humanact12", "actor_humanact12")
umcvae_uestc = _trainer("umcvae_uestc", "actor_uestc")
umcvae_babel = _trainer("umcvae_babel", "actor_babel")

recognizer_humanact12 = declare_recognizer(__name__, "recognizer_humanact12", "actor_humanact12")
recognizer_uestc = declare_recognizer(__name__, "recognizer_uestc", "actor_uestc")
recognizer_babel = declare_recognizer(__name__, "recognizer_babel", "actor_babel")
eval_umcvae_humanact12 = declare_eval(__name__, "eval_umcvae_humanact12", "umcvae_humanact12",
                                      "recognizer_humanact12", "actor_humanact12")
eval_umcvae_uestc = declare_eval(__name__, "eval_umcvae_uestc", "umcvae_uestc", "recognizer_uestc", "actor_uestc")
eval_umcvae_babel = declare_eval(__name__, "eval_umcvae_babel", "umcvae_babel", "recognizer_babel", "actor_babel")

dag = Dag("train_umcvae", sources=list(sources.dag.sources.values()),
          stages=[*sources.dag.stages, umcvae_humanact12, umcvae_uestc, umcvae_babel,
                  recognizer_humanact12, recognizer_uestc, recognizer_babel,
                  eval_umcvae_humanact12, eval_umcvae_uestc, eval_umcvae_babel],
          description="UM-CVAE on HumanAct12, UESTC and BABEL (ACTOR representation shards), evaluated")
