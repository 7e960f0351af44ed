"""Global reduce, broadcast consumer, grouping, join and a fragile stage."""

import math
from dataclasses import dataclass

import numpy as np

from pipeline import Input, Json, Schema, stage

from .parse import VECTOR

TOTAL = Schema(name="toy_total", version="1", body=Json())
LABELLED = Schema(name="toy_labelled", version="1", body=Json())


@stage(name="total", version="1", inputs={"parts": Input("square")}, output=TOTAL, granularity="global")
def total(parts):
    acc = math.fsum(float(parts[c].sum()) for c in parts)
    return {"sum": acc, "clips": len(parts)}


@stage(name="offset", version="1", inputs={"values": Input("square"), "total": Input("total", broadcast=True)},
       output=VECTOR)
def offset(values, total):
    return values - total["sum"]


@dataclass(frozen=True)
class BucketParams:
    size: int = 3


def buckets(clip_ids, params):
    return {f"b{i // params.size:03d}": clip_ids[i:i + params.size] for i in range(0, len(clip_ids), params.size)}


@stage(name="bucket", version="1", inputs={"values": Input("offset")}, params=BucketParams, output=TOTAL,
       granularity="group", group_by=buckets)
def bucket(values, params, group_id):
    return {"group": group_id, "members": list(values), "sum": math.fsum(float(values[c].sum()) for c in values)}


@stage(name="labelled", version="1", inputs={"values": Input("parse"), "meta": Input("meta")}, output=LABELLED)
def labelled(values, meta):
    import json

    label = json.loads(meta.read_bytes())["label"]
    return {"label": label, "n": int(values.shape[0])}


@stage(name="positive", version="1", inputs={"values": Input("parse")}, output=VECTOR)
def positive(values):
    if (values < 0).any():
        raise ValueError(f"negative value {float(values[values < 0][0])}")
    return np.sqrt(values)
