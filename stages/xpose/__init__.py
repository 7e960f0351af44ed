"""DSAG ExPose refinement: temporal smoothing and finger single-axis refinement (docs/xpose.md)."""
