"""HumanML3D rebuilt from its sources: AMASS (+ SMPL+H models) and HumanAct12 through the
index.csv crops and mirrors to the 263-dim features and their statistics.

sources -> ``amass_clips`` / ``humanact12_clip`` -> ``hml_pose_data`` -> ``hml_crops`` ->
``hml_mirror`` -> ``humanml3d_joints`` (captions, split) -> ``hml_features`` -> ``hml_stats``
(Mean/Std as shipped) and ``hml_stats_t2m`` (the feat_bias training variant). ``motionpipe
export hml3d --out DIR`` writes the HumanML3D folder layout from these outputs.
"""

from dags import views
from pipeline import Dag
from stages.steps import humanml3d_features as feat
from stages.datasets import amass, body_models, humanact12, humanml3d
from stages.datasets.catalogue import sources_of
from stages.steps.shards import view_stages

DATASETS = [amass.DATASET, humanact12.DATASET, body_models.DATASET, humanml3d.DATASET]
_shards = view_stages(views.HML263)

dag = Dag(
    "humanml3d",
    sources=sources_of(DATASETS, only=("amass", "humanact12", "body_models", "hml_index", "hml_texts",
                                       "hml_splits_files")),
    stages=[humanact12.humanact12_clip, amass.amass_body_models, amass.amass_clips, *humanml3d.DATASET.stages,
            feat.hml_features, feat.hml_stats, feat.hml_stats_t2m, *_shards],
    description="HumanML3D from AMASS + HumanAct12: crops, mirrors, 263-dim features, Mean/Std",
)
