"""Stages that turn a dataset view into deterministic tar shards (docs/shards.md).

For a :class:`stages.shards.views.View` named ``v``:

* ``v_samples`` (per clip, expand): the view's sample of each clip, under the child id
  ``<split>/<clip id>`` (so that splits are separate shard sets), or nothing for a clip the view
  leaves out;
* ``v_shards`` (grouped): consecutive samples of one split, in sorted order, packed into one tar
  (``samples_per_shard`` each, or up to ``target_bytes``), optionally zstd-compressed as a whole;
  the output is the shard file's bytes and its offset index;
* ``v_shard_set`` (global): the shard list with sha256 and counts, the view's descriptor and its
  statistics (e.g. Mean/Std), what ``shards.json`` holds.

``motionpipe export shards --view v --out DIR`` writes the folder (stages/shards/format.py).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pipeline import Input, family
from schemas.shards import SHARD, sample_schema, shard_set_schema
from stages.shards.views import View


@dataclass(frozen=True)
class ShardParams:
    samples_per_shard: int = 0  # > 0: fixed count per shard; 0: fill up to target_bytes
    target_bytes: int = 256 * 1024 * 1024
    compression: Literal["none", "zstd"] = "none"


def shard_groups(clip_ids: list[str], params: ShardParams, sizes: dict[str, int]) -> dict[str, list[str]]:
    """``<split>/<clip>`` ids -> ``<split>/shard-00000``... in sorted order: a fixed count per shard,
    or as many samples as fit ``target_bytes`` (their stored sizes; at least one per shard)."""
    groups: dict[str, list[str]] = {}
    by_split: dict[str, list[str]] = {}
    for clip in clip_ids:
        by_split.setdefault(clip.split("/", 1)[0], []).append(clip)
    for split, clips in sorted(by_split.items()):
        shard: list[str] = []
        total = 0
        index = 0
        for clip in clips:
            full = (params.samples_per_shard > 0 and len(shard) >= params.samples_per_shard) or (
                params.samples_per_shard <= 0 and shard and total + sizes.get(clip, 0) > params.target_bytes)
            if full:
                groups[f"{split}/shard-{index:05d}"] = shard
                shard, total, index = [], 0, index + 1
            shard.append(clip)
            total += sizes.get(clip, 0)
        if shard:
            groups[f"{split}/shard-{index:05d}"] = shard
    return groups


def _sample_inputs(view: View) -> dict[str, Input]:
    return {p: Input(s, optional=p in view.optional) for p, s in view.inputs.items()}


def _shard_set_inputs(view: View) -> dict[str, Input]:
    ports = {"shards": Input(f"{view.name}_shards")}
    ports.update({f"stats_{name}": Input(stage_name) for name, (stage_name, _) in view.stats.items()})
    return ports


@family(version=lambda view: view.version, inputs=_sample_inputs, output=sample_schema, expand=True)
def view_samples(clip_id: str, *, view: View, **ports: Any) -> dict:
    """The view's sample of one clip under ``<split>/<clip id>``, or nothing (the view leaves it out)."""
    built = view.build(**ports)
    if built is None:
        return {}
    split, tensors, meta = built
    if "/" in split or not split:
        raise ValueError(f"{clip_id}: split name {split!r} must be a non-empty name without '/'")
    # the clip's own id: a view over another view's samples (units ``<split>/<clip>``) keeps one split level
    return {f"{split}/{meta.get('clip_id', clip_id)}": {**{k: np.asarray(v, order="C") for k, v in tensors.items()},
                                                       "meta": meta}}


@family(version="1", inputs=lambda view: {"samples": Input(f"{view.name}_samples")}, params=ShardParams,
        output=SHARD, granularity="group", group_by=shard_groups)
def view_shards(samples: Any, params: ShardParams, group_id: str, *, view: View) -> dict:
    """One tar of consecutive samples of one split: its bytes and offset index."""
    from stages.shards.format import encode_sample, write_shard

    encoded = []
    for child in sorted(samples):
        rec = samples[child]
        encoded.append(encode_sample(rec["meta"]["clip_id"], {k: rec[k] for k in view.tensors}, rec["meta"]))
    data, index = write_shard(encoded, group_id.rsplit("/", 1)[1] + (".tar.zst" if params.compression == "zstd"
                                                                       else ".tar"), params.compression)
    return {"data": np.frombuffer(data, np.uint8).copy(), "index": index}


@family(version="1", inputs=_shard_set_inputs, output=shard_set_schema, granularity="global")
def view_shard_set(*, view: View, **ports: Any) -> dict:
    """The shard list with sha256 and counts, the view's descriptor and its statistics."""
    shard_outputs = ports.pop("shards")
    splits: dict[str, list[dict[str, Any]]] = {}
    for group in sorted(shard_outputs):
        rec = shard_outputs[group]
        split, name = group.split("/", 1)
        data = rec["data"].tobytes()
        splits.setdefault(split, []).append({"name": name, "sha256": hashlib.sha256(data).hexdigest(),
                                             "bytes": len(data), "samples": len(rec["index"]["samples"]),
                                             "compression": rec["index"]["compression"]})
    out: dict[str, Any] = {"manifest": {"dataset": view.descriptor(), "splits": splits,
                                        "samples": {s: sum(x["samples"] for x in v) for s, v in splits.items()}}}
    for name, (stage_name, field_name) in view.stats.items():
        stats = ports[f"stats_{name}"]
        value = stats["*"] if "*" in stats else None
        if value is None:
            raise ValueError(f"{view.name}: statistics {name!r} from stage {stage_name!r} are not built")
        out[name] = np.asarray(value[field_name], np.float32).reshape(-1)
    return out


def view_stages(view: View) -> list:
    """The three stages of ``view`` (see the module docstring): instances of :func:`view_samples`,
    :func:`view_shards` and :func:`view_shard_set` named after it."""
    return [view_samples.instance(f"{view.name}_samples", view=view),
            view_shards.instance(f"{view.name}_shards", view=view),
            view_shard_set.instance(f"{view.name}_shard_set", view=view)]
