"""Record schemas of the Xpose refinement (stages/steps/xpose.py; docs/xpose.md).

``expose_sample``: one sample's ExPose fits as ``stages.readers.expose.ExposeSample.to_record``
writes them (F frames, 2 person slots, 52 ``dsag52`` rotations in the ExPose camera frame, 10
betas); the ``*_expose*`` stages' output, and what ``ExposeSample.from_record`` checks.

The other rotations are (T, 2, 52, 3, 3) float32 on ``dsag52`` in the Kinect camera frame; person
axis 1 is in Kinect body order after pairing; ``valid`` (T, 2) marks real frames of present persons.
"""

from pipeline.schema import Array, Json, Schema

EXPOSE_SAMPLE = Schema(name="expose_sample", version="1", fields={
    "frame_ids": Array("int64", ("F",)), "rotations": Array("float32", ("F", 2, 52, 3, 3)),
    "present": Array("bool", ("F", 2)), "betas": Array("float32", ("F", 2, 10)),
    "center_px": Array("float32", ("F", 2, 2)), "transl": Array("float32", ("F", 2, 3)),
    "joints_cam": Array("float32", ("F", 2, 3)), "meta": Json()})

XPOSE_SEQUENCE = Schema(name="xpose_sequence", version="1", fields={
    "rotations": Array("float32", ("T", 2, 52, 3, 3)), "valid": Array("bool", ("T", 2)),
    "root": Array("float32", ("T", 2, 3)), "wrists": Array("float32", ("T", 2, 2, 3)),
    "rest": Array("float32", (2, 52, 3)), "frame_ids": Array("int64", ("T",)), "meta": Json()})

XPOSE_DSAG = Schema(name="xpose_dsag", version="1", fields={
    "x": Array("float32", ("T", 2, 52, 3)), "pose": Array("float32", ("T", 2, 52, 3, 3)),
    "rot6d": Array("float32", ("T", 2, 52, 6)), "mean_pose": Array("float32", (2, 52, 3)),
    "root": Array("float32", ("T", 2, 1, 3)), "root_residual": Array("float32", ("T", 6)),
    "wrists": Array("float32", ("T", 12)), "length_code": Array("float32", ("T", 1)),
    "mask": Array("bool", ("T", 2)), "meta": Json()})

XPOSE_ACTOR = Schema(name="xpose_actor", version="1", fields={
    "poses": Array("float32", ("T", 156)), "joints3D": Array("float32", ("T", 52, 3)), "meta": Json()})

XPOSE_JSON = Schema(name="xpose_json", version="1", body=Json())
FINGER_AXES = Schema(name="xpose_finger_axes", version="1", fields={
    "axes": Array("float64", ("G", 30, 3)), "frames": Array("int64", ("G",)), "meta": Json()})
