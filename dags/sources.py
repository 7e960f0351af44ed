"""Raw sources -> canonical clip records: NTU RGB+D, HumanAct12 (raw and ACTOR), UESTC (ACTOR),
AMASS + BABEL, Human3.6M (exp maps, D3_Positions, VideoPose3D) and HumanML3D's joint set
(index.csv, texts, splits over AMASS + HumanAct12): every dataset module of ``stages/datasets``
but ExPose's. Every source is optional: leave its ``[sources.<name>]`` out and its stages have
nothing to do (body models, HumanML3D's texts and split lists and BABEL's label index are
supplementary: left out, the stages that read them run without)."""

from pathlib import Path

from dags import views
from pipeline import Dag
from stages.datasets import amass, babel, body_models, h36m, humanact12, humanml3d, ntu, uestc
from stages.datasets.catalogue import example_paths, sources_of, stages_of
from stages.steps.previews import preview_stages
from stages.steps.shards import view_stages

DATASETS = [ntu.DATASET, humanact12.DATASET, uestc.DATASET, body_models.DATASET, amass.DATASET, babel.DATASET,
            h36m.DATASET, humanml3d.DATASET]

_shards = [st for view in (views.ACTOR, views.ACTOR_HUMANACT12, views.ACTOR_UESTC, views.ACTOR_BABEL)
           for st in view_stages(view)]

# Skeleton previews, one per action class (stages/steps/previews.py; docs/previews.md).
_previews = [st for name, clips in (("preview_humanact12", "humanact12_clip"), ("preview_ntu", "ntu_clip"),
                                    ("preview_uestc", "uestc_clips"), ("preview_babel", "babel_segments"))
             for st in preview_stages(name, clips)]

dag = Dag(
    "sources",
    sources=sources_of(DATASETS),
    stages=[*stages_of(DATASETS), *_shards, *_previews],
    description="every raw source through its reader into canonical clip records",
)


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic raw datasets under ``root/raw`` (``motionpipe synth``; quirks are for ``synth --quirks``)."""
    from stages.datasets.catalogue import synth_names, synthesize

    synthesize(root / "raw", synth_names(), clips, seed)
    return example_paths(DATASETS)
