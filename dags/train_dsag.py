"""DSAG trained from our shards: the ``dsag`` (NTU-Xpose) and ``dsag_ha12`` (HumanAct12-Xpose)
views -> ``dsag_ntu`` / ``dsag_humanact12`` (stages/action_train_stages.py; docs/training.md).

``[params.dsag_ntu]`` / ``[params.dsag_humanact12]``: preset, max_steps, batch_size, seed, kl
(constant as released, or cyclic as the paper says).

Evaluation: ``recognizer_ntu`` (on ``dsag``) / ``recognizer_ha12`` (on ``dsag_ha12``) train the GRU
feature extractor on the real shards, and ``eval_dsag_ntu`` / ``eval_dsag_humanact12`` run the action
protocol (20 seeds for a paper-preset model, 3 for tiny, unless ``seeds`` is set;
``stages/evaluation/eval_stages.py``; ``[params.eval_dsag_*]``, ``[params.recognizer_*]``).
"""

import dataclasses

from dags import humanact12_xpose, ntu_xpose
from pipeline import Dag, Input
from stages import action_train_stages as ats
from stages.declare import declare
from stages.evaluation.eval_stages import declare_eval, declare_recognizer
from schemas.training import CHECKPOINT


def _trainer(name: str, view: str):
    return declare(__name__, ats.train_dsag_stage, name, version="1",
                   inputs={"shards": Input(f"{view}_shards"), "shard_set": Input(f"{view}_shard_set")},
                   params=ats.DSAGTrainParams, output=CHECKPOINT, granularity="global")


dsag_ntu = _trainer("dsag_ntu", "dsag")
dsag_humanact12 = _trainer("dsag_humanact12", "dsag_ha12")
recognizer_ntu = declare_recognizer(__name__, "recognizer_ntu", "dsag")
recognizer_ha12 = declare_recognizer(__name__, "recognizer_ha12", "dsag_ha12")
eval_dsag_ntu = declare_eval(__name__, "eval_dsag_ntu", "dsag_ntu", "recognizer_ntu", "dsag")
eval_dsag_humanact12 = declare_eval(__name__, "eval_dsag_humanact12", "dsag_humanact12", "recognizer_ha12", "dsag_ha12")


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
