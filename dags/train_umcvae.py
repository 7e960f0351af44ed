"""UM-CVAE trained from our shards: the sources DAG's ``actor_humanact12``, ``actor_uestc`` and
``actor_babel`` views -> ``umcvae_humanact12`` / ``umcvae_uestc`` / ``umcvae_babel``
(stages/steps/action_training.py; docs/training.md). BABEL-60: ``[params.babel_segments] subset =
"babel60"``.

``[params.umcvae_*]``: preset, max_steps, batch_size, seed, lambda_kl (1e-5 HumanAct12, 1e-6 UESTC
and BABEL, as the seed papers).

Evaluation: ``recognizer_humanact12`` / ``recognizer_uestc`` / ``recognizer_babel`` train the GRU
feature extractor on each view's real shards, and ``eval_umcvae_<dataset>`` runs the action protocol
(20 seeds for a paper-preset model, 3 for tiny, unless ``seeds`` is set) on the trained model
(``stages/steps/action_evaluation.py``; ``[params.eval_umcvae_*]``, ``[params.recognizer_*]``).
"""

from dags import sources
from pipeline import Dag
from stages.steps import action_training as ats
from stages.steps.action_evaluation import action_eval, recognizer, view_ports

umcvae_humanact12 = ats.train_umcvae_stage.instance("umcvae_humanact12", inputs=view_ports("actor_humanact12"))
umcvae_uestc = ats.train_umcvae_stage.instance("umcvae_uestc", inputs=view_ports("actor_uestc"))
umcvae_babel = ats.train_umcvae_stage.instance("umcvae_babel", inputs=view_ports("actor_babel"))

recognizer_humanact12 = recognizer("recognizer_humanact12", "actor_humanact12")
recognizer_uestc = recognizer("recognizer_uestc", "actor_uestc")
recognizer_babel = recognizer("recognizer_babel", "actor_babel")
eval_umcvae_humanact12 = action_eval("eval_umcvae_humanact12", "umcvae_humanact12", "recognizer_humanact12",
                                     "actor_humanact12")
eval_umcvae_uestc = action_eval("eval_umcvae_uestc", "umcvae_uestc", "recognizer_uestc", "actor_uestc")
eval_umcvae_babel = action_eval("eval_umcvae_babel", "umcvae_babel", "recognizer_babel", "actor_babel")

dag = Dag("train_umcvae", sources=list(sources.dag.sources.values()),
          stages=[*sources.dag.stages, umcvae_humanact12, umcvae_uestc, umcvae_babel,
                  recognizer_humanact12, recognizer_uestc, recognizer_babel,
                  eval_umcvae_humanact12, eval_umcvae_uestc, eval_umcvae_babel],
          description="UM-CVAE on HumanAct12, UESTC and BABEL (ACTOR representation shards), evaluated")
