"""Raw sources -> canonical clip records: NTU RGB+D, HumanAct12 (raw and ACTOR), UESTC (ACTOR),
AMASS + BABEL, Human3.6M (exp maps, D3_Positions, VideoPose3D) and HumanML3D's joint set
(index.csv, texts, splits over AMASS + HumanAct12). Every source is optional: leave its
``[sources.<name>]`` out and its stages have nothing to do (body models, HumanML3D's texts and split
lists and BABEL's label index are supplementary: left out, the stages that read them run without)."""

from pathlib import Path

from dags import views
from pipeline import Dag, Source
from stages import amass_babel as ab
from stages import humanml3d_joints as hml
from stages import sources as s
from stages.declare import bind
from stages.mapping import h36m17, h36m_ltd22, humanact12_mapped
from stages.preview_stages import preview_stages
from stages.shard_stages import view_stages


def text_id(rel: str) -> str:
    """``texts/000000.txt`` -> ``000000``."""
    return rel.rsplit("/", 1)[-1].rsplit(".", 1)[0]


_shards = [st for view in (views.ACTOR, views.ACTOR_HUMANACT12, views.ACTOR_UESTC, views.ACTOR_BABEL)
           for st in view_stages(__name__, view)]
bind(globals(), _shards)

# Skeleton previews, one per action class (stages/preview_stages.py; docs/previews.md).
_previews = [st for name, clips in (("preview_humanact12", "humanact12_clip"), ("preview_ntu", "ntu_clip"),
                                    ("preview_uestc", "uestc_clips"), ("preview_babel", "babel_segments"))
             for st in preview_stages(__name__, name, clips)]
bind(globals(), _previews)

dag = Dag(
    "sources",
    sources=[
        Source("ntu", pattern="*.skeleton", optional=True),
        Source("humanact12", pattern="*.npy", optional=True),
        Source("humanact12_actor", pattern="humanact12poses.pkl", clip_id=s.release_id, optional=True),
        Source("uestc", pattern="vibe_cache_refined.pkl", clip_id=s.release_id, optional=True),
        Source("uestc_names", pattern="info/names.txt", clip_id=s.release_id, optional=True),
        Source("uestc_frames", pattern="info/num_frames_min.txt", clip_id=s.release_id, optional=True),
        Source("uestc_classes", pattern="info/action_classes.txt", clip_id=s.release_id, optional=True),
        Source("body_models", pattern="*", optional=True, supplementary=True),
        Source("amass", pattern="*.npz", optional=True),
        Source("babel", pattern="{train,val,test,extra_train,extra_val}.json", optional=True),
        Source("babel_labels", pattern="action_label_2_idx.json", clip_id=s.release_id, optional=True, supplementary=True),
        Source("h36m_expmap", pattern="S*/*_*.txt", clip_id=s.h36m_expmap_clip_id, optional=True),
        Source("h36m_d3", pattern="S*/MyPoseFeatures/D3_Positions/{*.cdf,*.cdf.mat}", clip_id=s.h36m_d3_clip_id, optional=True),
        Source("h36m_videopose3d", pattern="data_3d_h36m.npz", clip_id=s.release_id, optional=True),
        Source("hml_index", pattern="index.csv", clip_id=s.release_id, optional=True),
        Source("hml_texts", pattern="texts/*.txt", clip_id=text_id, optional=True, supplementary=True),
        Source("hml_splits_files", pattern="{train,val,test,train_val,all}.txt", optional=True, supplementary=True),
    ],
    stages=[s.ntu_clip, s.humanact12_clip, s.body_model, s.humanact12_actor_clips, s.uestc_clips,
            humanact12_mapped,
            ab.amass_body_models, ab.amass_clips, ab.babel_sequences, ab.babel_sequence, ab.babel_index,
            ab.babel_annotations, ab.babel_label_index, ab.babel_segments,
            s.h36m_expmap_clip, s.h36m_d3_clip, s.h36m_videopose3d_clips, h36m17, h36m_ltd22,
            hml.hml_index_rows, hml.hml_row, hml.hml_rows_by_source, hml.hml_splits, hml.hml_pose_data,
            hml.hml_crops, hml.hml_mirror, hml.hml_texts_of_original, hml.humanml3d_joints, *_shards,
            *_previews],
    description="every raw source through its reader into canonical clip records",
)


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic raw datasets under ``root/raw`` (``motionpipe synth``; quirks are for ``synth --quirks``)."""
    from stages.synth.datasets import SOURCES, synthesize

    synthesize(root / "raw", list(SOURCES), clips, seed)
    return {"ntu": "raw/ntu", "humanact12": "raw/humanact12", "humanact12_actor": "raw/HumanAct12Poses",
            "uestc": "raw/uestc", "uestc_names": "raw/uestc", "uestc_frames": "raw/uestc",
            "uestc_classes": "raw/uestc", "amass": "raw/amass", "babel": "raw/babel/babel_v1.0_release",
            "babel_labels": "raw/babel", "h36m_expmap": "raw/h36m/dataset", "h36m_d3": "raw/h36m",
            "h36m_videopose3d": "raw/h36m", "hml_index": "raw/humanml3d", "hml_texts": "raw/humanml3d",
            "hml_splits_files": "raw/humanml3d"}
