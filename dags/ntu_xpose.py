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
from pipeline import Dag, Input
from stages.steps import xpose as xs
from stages.datasets import body_models, expose, ntu
from stages.datasets.catalogue import sources_of


@dataclass(frozen=True)
class SmplxModelParams:
    model_type: Literal["smplx"] = "smplx"
    gender: Literal["neutral", "male", "female"] = "neutral"
    num_betas: int = 10


xpose_body_model = body_models.body_model_choice.instance("xpose_body_model", params=SmplxModelParams)

_xpose = xs.xpose_chain("ntu", xs.ntu_sequence, {"expose": Input("ntu_expose"),
                                                  "kinect": Input("ntu_clip", optional=True),
                                                  "model": Input("xpose_body_model", broadcast=True)}, views.DSAG)
_sources = sources_of([ntu.DATASET, expose.DATASET, body_models.DATASET],
                      only=("ntu", "expose", "expose_h5", "body_models"))
_expose = [expose.ntu_expose_npz, expose.ntu_expose_h5, expose.ntu_expose]
dag = Dag("ntu_xpose", sources=_sources, stages=[ntu.ntu_clip, xpose_body_model, *_expose, *_xpose],
          description="NTU-Xpose: ExPose + Kinect -> smoothed, finger-refined 52-joint DSAG/ACTOR data")


def example_workspace(root: Path, clips: int = 12, seed: int = 0) -> dict[str, str]:
    """Synthetic NTU videos' ExPose outputs and Kinect files under ``root/raw/xpose``."""
    from stages.synth.xpose_dataset import synth_xpose

    synth_xpose(root / "raw" / "xpose", clips, seed)
    return {"ntu": "raw/xpose/ntu", "expose": "raw/xpose/expose"}
