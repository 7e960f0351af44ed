"""HumanAct12-Xpose: ExPose outputs on HumanAct12's view-2 frames + the HumanAct12 joints' root.

No public code exists for it (models_dsag_umcvae.md §0); this DAG applies NTU-Xpose's refinement
to one person: ``ha12_expose_npz`` -> ``ha12_xpose_sequence`` -> the shared smoothing, finger
refinement and layouts (``ha12_xpose_*``). docs/xpose.md.
"""

from pathlib import Path

from dags import views
from dags.ntu_xpose import xpose_body_model
from pipeline import Dag, Input, Source
from stages import sources as s
from stages import xpose_stages as xs
from stages.declare import bind, declare
from stages.shard_stages import view_stages

_expose, _expose_name = xs.expose_source_stages(__name__, "ha12", "expose_humanact12", None)
ha12_xpose_sequence = declare(
    __name__, xs.humanact12_sequence, "ha12_xpose_sequence", version="1",
    inputs={"expose": Input(_expose_name), "joints": Input("humanact12_clip", optional=True),
            "model": Input("xpose_body_model", broadcast=True)},
    params=xs.HumanAct12SequenceParams, output=xs.XPOSE_SEQUENCE, expand=True)
_tail = xs.refinement_stages(__name__, "ha12", "ha12_xpose_sequence")
bind(globals(), _expose + _tail)

_shards = view_stages(__name__, views.DSAG_HA12)
bind(globals(), _shards)

dag = Dag(
    "humanact12_xpose",
    sources=[Source("humanact12", pattern="*.npy", optional=True),
             Source("expose_humanact12", pattern="*_params.npz", clip_id=xs.detection_id, optional=True),
             Source("body_models", pattern="*", optional=True, supplementary=True)],
    stages=[s.humanact12_clip, xpose_body_model, *_expose, ha12_xpose_sequence, *_tail, *_shards],
    description="HumanAct12-Xpose: ExPose + HumanAct12 root -> smoothed, finger-refined 52-joint data",
)


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic HumanAct12 clips and their ExPose outputs under ``root/raw/xpose``."""
    from stages.synth.xpose_dataset import synth_xpose

    synth_xpose(root / "raw" / "xpose", clips, seed)
    return {"humanact12": "raw/xpose/humanact12", "expose_humanact12": "raw/xpose/expose_humanact12"}
