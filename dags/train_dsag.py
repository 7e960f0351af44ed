"""DSAG trained from our shards: the ``dsag`` (NTU-Xpose) and ``dsag_ha12`` (HumanAct12-Xpose)
views -> ``dsag_ntu`` / ``dsag_humanact12`` (stages/steps/action_training.py; docs/training.md).

``[params.dsag_ntu]`` / ``[params.dsag_humanact12]``: preset, max_steps, batch_size, seed, kl
(constant as released, or cyclic as the paper says).

Evaluation: ``recognizer_ntu`` (on ``dsag``) / ``recognizer_ha12`` (on ``dsag_ha12``) train the GRU
feature extractor on the real shards, and ``eval_dsag_ntu`` / ``eval_dsag_humanact12`` run the action
protocol (20 seeds for a paper-preset model, 3 for tiny, unless ``seeds`` is set;
``stages/steps/action_evaluation.py``; ``[params.eval_dsag_*]``, ``[params.recognizer_*]``).
"""

import dataclasses

from dags import humanact12_xpose, ntu_xpose
from pipeline import Dag
from stages.steps import action_training as ats
from stages.steps.action_evaluation import action_eval, recognizer, view_ports

dsag_ntu = ats.train_dsag_stage.instance("dsag_ntu", inputs=view_ports("dsag"))
dsag_humanact12 = ats.train_dsag_stage.instance("dsag_humanact12", inputs=view_ports("dsag_ha12"))
recognizer_ntu = recognizer("recognizer_ntu", "dsag")
recognizer_ha12 = recognizer("recognizer_ha12", "dsag_ha12")
eval_dsag_ntu = action_eval("eval_dsag_ntu", "dsag_ntu", "recognizer_ntu", "dsag")
eval_dsag_humanact12 = action_eval("eval_dsag_humanact12", "dsag_humanact12", "recognizer_ha12", "dsag_ha12")


def _unique(items, key):
    seen: dict = {}
    for item in items:
        seen.setdefault(key(item), item)
    return list(seen.values())


# Either dataset may be left out of the toml: every source is optional here (a trainer whose view
# has no samples fails with a message naming the missing split).
_sources = [dataclasses.replace(src, optional=True) for src in
            _unique([*ntu_xpose.dag.sources.values(), *humanact12_xpose.dag.sources.values()], lambda s: s.name)]

dag = Dag("train_dsag",
          sources=_sources,
          stages=_unique([*ntu_xpose.dag.stages, *humanact12_xpose.dag.stages], lambda s: s.name)
          + [dsag_ntu, dsag_humanact12, recognizer_ntu, recognizer_ha12, eval_dsag_ntu, eval_dsag_humanact12],
          description="DSAG on NTU-Xpose and HumanAct12-Xpose (DSAG-layout shards), evaluated")
