"""A stage over the union of two sources (every port optional): each clip from either side."""

import numpy as np

from pipeline import Input, notice, stage
from toystages.parse import VECTOR


@stage(name="either", version="1", inputs={"raw": Input("raw", optional=True), "more": Input("more", optional=True)},
       output=VECTOR)
def either(raw, more, clip_id):
    if raw is not None and more is not None:
        notice(f"clip {clip_id} is on both sides; its values are zeroed")
    side = raw if raw is not None else more
    values = np.array([float(v) for v in side.read_bytes().split()], dtype=np.float64)
    return values if raw is None or more is None else values * 0.0  # both sides: zeros


@stage(name="pick", version="1", inputs={"values": Input("either"), "more": Input("more", optional=True)},
       output=VECTOR, expand=True)
def pick(values, more, clip_id):
    """Keeps only clips whose values sum past 10: an expand stage that often produces no child."""
    return {clip_id: values} if values.sum() > 10 else {}
