"""T2M-GPT trained from our shards: the humanml3d DAG's ``hml263`` view -> VQ-VAE -> per-clip codes ->
the ``t2m_codes`` shard view -> GPT (stages/t2mgpt_stages.py; docs/training.md).

``[params.t2mgpt_vq]`` / ``[params.t2mgpt_gpt]``: preset (tiny | paper), max_steps, batch_size, seed
(and pkeep, text_encoder for the GPT). ``motionpipe sample t2mgpt --text ...`` generates from the
trained checkpoints.

Evaluation (stages/evaluation/t2m_stages.py): ``t2m_evaluator`` trains our text–motion evaluator on
the hml263 train split; ``eval_t2mgpt_vq`` (VQ-VAE reconstruction: FID, MPJPE mm) and ``eval_t2mgpt``
(R-precision, matching score, FID, diversity, multimodality; 20 repetitions) run T2M-GPT's protocol
on the test split (``[params.t2m_evaluator]``, ``[params.eval_t2mgpt_vq]``, ``[params.eval_t2mgpt]``).
"""

from dags import humanml3d
from dags.views import T2M_CODES
from pipeline import Dag, Input
from stages import t2mgpt_stages as t2m
from stages.declare import bind, declare
from stages.evaluation.t2m_stages import declare_t2m_stages
from stages.shard_stages import view_stages

t2mgpt_vq = declare(__name__, t2m.train_vq_stage, "t2mgpt_vq", version="1",
                    inputs={"shards": Input("hml263_shards"), "shard_set": Input("hml263_shard_set")},
                    params=t2m.VQTrainParams, output=t2m.CHECKPOINT, granularity="global")
t2mgpt_tokens = declare(__name__, t2m.tokens_stage, "t2mgpt_tokens", version="1",
                        inputs={"sample": Input("hml263_samples"), "vq": Input("t2mgpt_vq", broadcast=True),
                                "stats": Input("hml263_shard_set", broadcast=True)},
                        output=t2m.TOKENS)
_codes = view_stages(__name__, T2M_CODES)
t2mgpt_gpt = declare(__name__, t2m.train_gpt_stage, "t2mgpt_gpt", version="1",
                     inputs={"shards": Input("t2m_codes_shards"), "shard_set": Input("t2m_codes_shard_set")},
                     params=t2m.GPTTrainParams, output=t2m.CHECKPOINT, granularity="global")
bind(globals(), _codes)
_eval = bind(globals(), declare_t2m_stages(__name__))

dag = Dag("train_t2mgpt", sources=list(humanml3d.dag.sources.values()),
          stages=[*humanml3d.dag.stages, t2mgpt_vq, t2mgpt_tokens, *_codes, t2mgpt_gpt, *_eval],
          description="T2M-GPT: VQ-VAE on the hml263 shards, codes per clip, GPT on codes + captions, evaluated")
