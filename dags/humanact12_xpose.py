"""HumanAct12-Xpose: ExPose outputs on HumanAct12's view-2 frames + the HumanAct12 joints' root.

No public code exists for it (models_dsag_umcvae.md §0); this DAG applies NTU-Xpose's refinement
to one person: ``ha12_expose_npz`` -> ``ha12_xpose_sequence`` -> the shared smoothing, finger
refinement and layouts (``ha12_xpose_*``). docs/xpose.md.
"""

from pathlib import Path

from dags import views
from dags.ntu_xpose import xpose_body_model
from pipeline import Dag, Input
from stages.steps import xpose as xs
from stages.datasets import body_models, expose, humanact12
from stages.datasets.catalogue import sources_of

_xpose = xs.xpose_chain("ha12", xs.humanact12_sequence, {"expose": Input("ha12_expose_npz"),
                                                          "joints": Input("humanact12_clip", optional=True),
                                                          "model": Input("xpose_body_model", broadcast=True)},
                        views.DSAG_HA12)
_sources = sources_of([humanact12.DATASET, expose.DATASET, body_models.DATASET],
                      only=("humanact12", "expose_humanact12", "body_models"))
dag = Dag("humanact12_xpose", sources=_sources, stages=[humanact12.humanact12_clip, xpose_body_model,
                                                        expose.ha12_expose_npz, *_xpose],
          description="HumanAct12-Xpose: ExPose + HumanAct12 root -> smoothed, finger-refined 52-joint data")


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic HumanAct12 clips and their ExPose outputs under ``root/raw/xpose``."""
    from stages.synth.xpose_dataset import synth_xpose

    synth_xpose(root / "raw" / "xpose", clips, seed)
    return {"humanact12": "raw/xpose/humanact12", "expose_humanact12": "raw/xpose/expose_humanact12"}
