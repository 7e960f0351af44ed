"""Stages over sources a workspace may leave out: an optional dataset and supplementary files."""

from dataclasses import dataclass

import numpy as np

from pipeline import Input, Json, Schema, stage
from toystages.parse import VECTOR

SUMMARY = Schema(name="toy_summary", version="1", body=Json())


@stage(name="extra_parse", version="1", inputs={"raw": Input("extra")}, output=VECTOR)
def extra_parse(raw):
    values = [float(tok) for tok in raw.read_bytes().split()]
    if not values:
        raise ValueError(f"{raw.rel}: no numbers")
    return np.asarray(values, dtype=np.float64)


@dataclass(frozen=True)
class KeepParams:
    above: float = -1e9  # keep clips whose sum exceeds this (a filter that may keep none)


@stage(name="extra_keep", version="1", inputs={"values": Input("extra_parse")}, params=KeepParams,
       output=VECTOR, expand=True)
def extra_keep(values, params, clip_id):
    return {clip_id: values} if values.sum() > params.above else {}


@stage(name="extra_total", version="1", inputs={"parts": Input("extra_keep")}, output=SUMMARY,
       granularity="global")
def extra_total(parts):
    return {"sum": float(sum(parts[c].sum() for c in parts)), "clips": len(parts)}


@stage(name="extra_report", version="1", inputs={"total": Input("extra_total")}, output=SUMMARY,
       granularity="global")
def extra_report(total):
    """A global stage over a global one: it reads the single output ``total["*"]``."""
    return {"report": total["*"]["sum"]}


@stage(name="extra_offset", version="1",
       inputs={"values": Input("parse"), "total": Input("extra_total", broadcast=True)}, output=VECTOR)
def extra_offset(values, total):
    return values - total["sum"]


@stage(name="model_table", version="1", inputs={"files": Input("models")}, output=SUMMARY, granularity="global")
def model_table(files):
    """Supplementary files: an empty set (source not configured) is a valid, empty table."""
    return {"models": sorted(files[c].rel for c in files)}


@stage(name="with_models", version="1",
       inputs={"values": Input("parse"), "models": Input("model_table", broadcast=True)}, output=VECTOR)
def with_models(values, models):
    return values * (1 + len(models["models"]))
