"""Parse whitespace-separated numbers (whitespace changes give identical bytes: early cutoff)."""

import os
import time
from dataclasses import dataclass

import numpy as np

from pipeline import Array, Input, Schema, stage

VECTOR = Schema(name="toy_vector", version="1", body=Array("float64", (None,)))


@dataclass(frozen=True)
class ParseParams:
    sleep_s: float = 0.0
    crash_on: str = ""  # a worker exits abruptly on this clip (worker-loss tests)


@stage(name="parse", version="1", inputs={"raw": Input("raw")}, params=ParseParams, output=VECTOR)
def parse(raw, params, clip_id):
    if params.sleep_s:
        time.sleep(params.sleep_s)
    if params.crash_on and clip_id == params.crash_on:
        os._exit(17)
    text = raw.read_bytes().decode("utf-8")
    values = [float(tok) for tok in text.split()]
    if not values:
        raise ValueError(f"{raw.rel}: no numbers")
    return np.asarray(values, dtype=np.float64)
