"""HumanML3D 263-dim features and their statistics, as stages.

* ``hml_features`` (per clip): the first 22 joints of a ``humanml3d_joints`` clip ->
  ``{"features": (T-1, 263) float32, "joints": (T-1, 22, 3) float32 (recover_from_ric, what
  HumanML3D stores in new_joints/), "meta"}``.
* ``hml_stats`` (global): Mean/Std over every clip (originals and mirrors) as the reference's
  ``cal_mean_variance`` computes them: per-dimension mean and population std over all rows, the
  std then replaced by its group average; float64 in sorted clip order, cast to float32 once.
* ``hml_stats_t2m`` (global): the text-to-motion / T2M-GPT training variant of the same std, with
  the root and contact groups divided by ``feat_bias``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline import Input, notice, stage
from pipeline.stage import GLOBAL_UNIT
from schemas.clip import ClipRecord
from schemas.humanml3d import FEATURES, STATS

# humanml3d_t2mgpt.md §4.1: the groups whose std the shipped Std.npy replaces by their average.
STD_GROUPS = ((0, 1), (1, 3), (3, 4), (4, 67), (67, 193), (193, 259), (259, 263))
# §4.2: text-to-motion's Text2MotionDataset divides these groups by opt.feat_bias (default 5).
FEAT_BIAS_GROUPS = ((0, 1), (1, 3), (3, 4), (259, 263))


@dataclass(frozen=True)
class FeatureParams:
    # "compat": the reference process_file, every quirk kept (docs/features.md); "fixed": the
    # hip-order, frame-0-identity and arcsin-sign quirks corrected.
    mode: Literal["compat", "fixed"] = "compat"


@stage(name="hml_features", version="1", inputs={"clip": Input("humanml3d_joints")}, params=FeatureParams,
       output=FEATURES)
def hml_features(clip: dict, params: FeatureParams) -> dict:
    """HumanML3D's ``process_file(joints[:, :22], 0.002)`` and ``recover_from_ric`` of the result."""
    from schemas.skeletons import get_mapping
    from stages.features.hml263 import hml263_features, recover_from_ric

    record = ClipRecord.from_record(clip)
    joints = get_mapping(record.skeleton, "t2m22").apply(record.joints[0]).astype(np.float64)
    features = hml263_features(joints, mode=params.mode)
    recovered = recover_from_ric(features, 22).astype(np.float32)
    # Captions and splits stay on the clip (humanml3d_joints): editing a text must not change
    # these bytes, or the statistics would rerun for nothing.
    meta = {"clip_id": record.clip_id, "mode": params.mode, "frames": int(features.shape[0]),
            "source_frames": record.frames, "fps": record.fps}
    return {"features": np.ascontiguousarray(features, dtype=np.float32), "joints": recovered, "meta": meta}


def _group_average(std: np.ndarray, groups) -> np.ndarray:
    out = std.copy()
    for lo, hi in groups:
        out[lo:hi] = std[lo:hi].mean()
    return out


def mean_std(feature_arrays) -> tuple[np.ndarray, np.ndarray, int, list[str]]:
    """Mean and population std (float64) over the rows of ``(clip_id, (T, 263))`` pairs in the
    given order, merging per-clip moments (Chan et al.); clips with a NaN are left out, as the
    reference's ``cal_mean_variance`` does. Returns (mean, std, rows, skipped ids)."""
    count, mean, m2 = 0, np.zeros(263), np.zeros(263)
    skipped = []
    for clip_id, arr in feature_arrays:
        x = np.asarray(arr, dtype=np.float64)
        if np.isnan(x).any():
            skipped.append(clip_id)
            continue
        n = x.shape[0]
        if n == 0:
            continue
        clip_mean = x.mean(axis=0)
        clip_m2 = ((x - clip_mean) ** 2).sum(axis=0)
        delta = clip_mean - mean
        total = count + n
        mean = mean + delta * (n / total)
        m2 = m2 + clip_m2 + delta ** 2 * (count * n / total)
        count = total
    if count == 0:
        raise ValueError("hml_stats: no clip without NaN to compute statistics from")
    return mean, np.sqrt(m2 / count), count, skipped


@stage(name="hml_stats", version="1", inputs={"features": Input("hml_features")}, output=STATS,
       granularity="global")
def hml_stats(features) -> dict:
    """Mean.npy / Std.npy as HumanML3D ships them (group-averaged std)."""
    mean, std, rows, skipped = mean_std((c, features[c]["features"]) for c in features)
    for clip_id in skipped:
        notice(f"clip {clip_id} has NaN features: left out of the statistics (as the reference does)")
    return {"mean": mean.astype(np.float32), "std": _group_average(std, STD_GROUPS).astype(np.float32),
            "meta": {"clips": len(features) - len(skipped), "rows": rows, "skipped": skipped,
                     "std_groups": [list(g) for g in STD_GROUPS]}}


@dataclass(frozen=True)
class T2MStatsParams:
    feat_bias: float = 5.0


@stage(name="hml_stats_t2m", version="1", inputs={"stats": Input("hml_stats")}, params=T2MStatsParams,
       output=STATS, granularity="global")
def hml_stats_t2m(stats, params: T2MStatsParams) -> dict:
    """The training normalisation of text-to-motion and T2M-GPT: root and contact std / feat_bias."""
    base = stats[GLOBAL_UNIT]
    std = base["std"].astype(np.float64)
    for lo, hi in FEAT_BIAS_GROUPS:
        std[lo:hi] /= params.feat_bias
    return {"mean": base["mean"], "std": std.astype(np.float32),
            "meta": {**base["meta"], "feat_bias": params.feat_bias,
                     "feat_bias_groups": [list(g) for g in FEAT_BIAS_GROUPS]}}
