"""T2M-GPT trained from our shards: the humanml3d DAG's ``hml263`` view -> VQ-VAE -> per-clip codes ->
the ``t2m_codes`` shard view -> GPT (stages/steps/t2mgpt.py; docs/training.md).

``[params.t2mgpt_vq]`` / ``[params.t2mgpt_gpt]``: preset (tiny | paper), max_steps, batch_size, seed
(and pkeep, text_encoder for the GPT). ``motionpipe sample t2mgpt --text ...`` generates from the
trained checkpoints.

Evaluation (stages/steps/t2m_evaluation.py): ``t2m_evaluator`` trains our text–motion evaluator on
the hml263 train split; ``eval_t2mgpt_vq`` (VQ-VAE reconstruction: FID, MPJPE mm) and ``eval_t2mgpt``
(R-precision, matching score, FID, diversity, multimodality; 20 repetitions) run T2M-GPT's protocol
on the test split (``[params.t2m_evaluator]``, ``[params.eval_t2mgpt_vq]``, ``[params.eval_t2mgpt]``).
"""

from dags import humanml3d
from dags.views import T2M_CODES
from pipeline import Dag
from stages.steps import t2mgpt
from stages.steps import t2m_evaluation as t2m_eval
from stages.steps.shards import view_stages

dag = Dag("train_t2mgpt", sources=list(humanml3d.dag.sources.values()),
          stages=[*humanml3d.dag.stages, t2mgpt.train_vq_stage, t2mgpt.tokens_stage, *view_stages(T2M_CODES),
                  t2mgpt.train_gpt_stage, t2m_eval.train_evaluator_stage, t2m_eval.eval_vq_stage, t2m_eval.eval_gpt_stage],
          description="T2M-GPT: VQ-VAE on the hml263 shards, codes per clip, GPT on codes + captions, evaluated")
