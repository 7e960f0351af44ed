"""Regrouping: a grouped stage whose groups are clips downstream (ExPose detections -> samples)."""

import numpy as np

from pipeline import Input, stage
from toystages.parse import VECTOR


def by_prefix(clip_ids, params):
    """``a_1``, ``a_2`` -> group ``a``."""
    groups: dict[str, list[str]] = {}
    for clip in clip_ids:
        groups.setdefault(clip.split("_", 1)[0], []).append(clip)
    return groups


@stage(name="gather", version="1", inputs={"values": Input("parse")}, output=VECTOR, granularity="group",
       group_by=by_prefix)
def gather(values, group_id):
    return np.concatenate([values[c] for c in sorted(values)])


@stage(name="per_group", version="1", inputs={"values": Input("gather")}, output=VECTOR)
def per_group(values, clip_id):
    return values * 2.0


@stage(name="stamped", version="1", inputs={"values": Input("parse")}, output=VECTOR)
def stamped(values):
    """Not deterministic on purpose: reads TOY_STAMP, which is not part of its key."""
    import os

    return values + float(os.environ.get("TOY_STAMP", "0"))


def by_bytes(clip_ids, params, sizes):
    """One group named after the total stored bytes of its inputs (sizes come from the engine)."""
    return {f"all-{sum(sizes[c] for c in clip_ids)}": list(clip_ids)}


@stage(name="sized", version="1", inputs={"values": Input("parse")}, output=VECTOR, granularity="group",
       group_by=by_bytes)
def sized(values, group_id):
    return np.array([float(len(values))])
