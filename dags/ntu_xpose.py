"""NTU-Xpose rebuilt from raw inputs: ExPose outputs on the NTU RGB frames + the Kinect skeletons.

sources -> ``ntu_clip`` (Kinect) and ``ntu_expose_npz`` / ``ntu_expose_h5`` -> ``ntu_expose`` ->
``ntu_xpose_sequence`` (class and view filter, person pairing, Kinect trajectory, crop/pad) ->
``ntu_xpose_smoothed`` -> ``ntu_xpose_finger_axes`` (global) -> ``ntu_xpose_refined`` ->
``ntu_xpose_dsag`` / ``ntu_xpose_actor``; ``ntu_xpose_report`` logs the pairing agreement.
``motionpipe export dsag-h5 --dag ntu_xpose --out FILE`` writes DSAG's h5. docs/xpose.md.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from dags import views
from pipeline import Dag, Input, Source
from stages import sources as s
from stages import xpose_stages as xs
from stages.declare import bind, declare
from stages.shard_stages import view_stages


@dataclass(frozen=True)
class SmplxModelParams:
    model_type: Literal["smplx"] = "smplx"
    gender: Literal["neutral", "male", "female"] = "neutral"
    num_betas: int = 10


xpose_body_model = declare(__name__, s.body_model.func, "xpose_body_model", version="1",
                              inputs={"files": Input("body_models")}, params=SmplxModelParams, output=s.BODY_MODEL,
                              granularity="global")

_expose, _expose_name = xs.expose_source_stages(__name__, "ntu", "expose", "expose_h5")
ntu_xpose_sequence = declare(
    __name__, xs.ntu_sequence, "ntu_xpose_sequence", version="1",
    inputs={"expose": Input(_expose_name), "kinect": Input("ntu_clip", optional=True),
            "model": Input("xpose_body_model", broadcast=True)},
    params=xs.SequenceParams, output=xs.XPOSE_SEQUENCE, expand=True)
_tail = xs.refinement_stages(__name__, "ntu", "ntu_xpose_sequence")
bind(globals(), _expose + _tail)

_shards = view_stages(__name__, views.DSAG)
bind(globals(), _shards)

dag = Dag(
    "ntu_xpose",
    sources=[Source("ntu", pattern="*.skeleton", optional=True),
             Source("expose", pattern="*_params.npz", clip_id=xs.detection_id, optional=True),
             Source("expose_h5", pattern="*.h5", optional=True),
             Source("body_models", pattern="*", optional=True, supplementary=True)],
    stages=[s.ntu_clip, xpose_body_model, *_expose, ntu_xpose_sequence, *_tail, *_shards],
    description="NTU-Xpose: ExPose + Kinect -> smoothed, finger-refined 52-joint DSAG/ACTOR data",
)


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic NTU videos' ExPose outputs and Kinect files under ``root/raw/xpose``."""
    from stages.synth.xpose_dataset import synth_xpose

    synth_xpose(root / "raw" / "xpose", clips, seed)
    return {"ntu": "raw/xpose/ntu", "expose": "raw/xpose/expose"}
