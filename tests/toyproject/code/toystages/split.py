"""Expand: a vector into fixed-size parts ``<clip>/part<i>``; square each part."""

import numpy as np

from pipeline import Input, stage

from .parse import VECTOR


@stage(name="split", version="1", inputs={"values": Input("scale")}, output=VECTOR, expand=True)
def split(values, clip_id):
    return {f"{clip_id}/part{i}": values[i * 2:(i + 1) * 2].copy() for i in range((len(values) + 1) // 2)}


@stage(name="square", version="1", inputs={"values": Input("split")}, output=VECTOR)
def square(values):
    return np.square(values)


@stage(name="collide", version="1", inputs={"values": Input("square")}, output=VECTOR, expand=True)
def collide(values, clip_id):
    """Every parent claims the same child id: all but one must be refused."""
    return {"shared": values}
