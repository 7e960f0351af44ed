"""HumanML3D rebuilt from its sources: AMASS (+ SMPL+H models) and HumanAct12 through the
index.csv crops and mirrors to the 263-dim features and their statistics.

sources -> ``amass_clips`` / ``humanact12_clip`` -> ``hml_pose_data`` -> ``hml_crops`` ->
``hml_mirror`` -> ``humanml3d_joints`` (captions, split) -> ``hml_features`` -> ``hml_stats``
(Mean/Std as shipped) and ``hml_stats_t2m`` (the feat_bias training variant). ``motionpipe
export hml3d --out DIR`` writes the HumanML3D folder layout from these outputs.
"""

from dags import views
from dags.sources import text_id
from pipeline import Dag, Source
from stages import amass_babel as ab
from stages import humanml3d_features as feat
from stages import humanml3d_joints as hml
from stages import sources as s
from stages.declare import bind
from stages.shard_stages import view_stages

_shards = view_stages(__name__, views.HML263)
bind(globals(), _shards)

dag = Dag(
    "humanml3d",
    sources=[
        Source("amass", pattern="*.npz", optional=True),
        Source("humanact12", pattern="*.npy", optional=True),
        Source("body_models", pattern="*", optional=True, supplementary=True),
        Source("hml_index", pattern="index.csv", clip_id=s.release_id, optional=True),
        Source("hml_texts", pattern="texts/*.txt", clip_id=text_id, optional=True, supplementary=True),
        Source("hml_splits_files", pattern="{train,val,test,train_val,all}.txt", optional=True, supplementary=True),
    ],
    stages=[s.humanact12_clip, ab.amass_body_models, ab.amass_clips,
            hml.hml_index_rows, hml.hml_row, hml.hml_rows_by_source, hml.hml_splits, hml.hml_pose_data,
            hml.hml_crops, hml.hml_mirror, hml.hml_texts_of_original, hml.humanml3d_joints,
            feat.hml_features, feat.hml_stats, feat.hml_stats_t2m, *_shards],
    description="HumanML3D from AMASS + HumanAct12: crops, mirrors, 263-dim features, Mean/Std",
)
