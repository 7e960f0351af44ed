"""``motionpipe export shards`` and ``motionpipe export actor-pkl``: a view's shards as files.

The ``<view>_shards`` outputs already hold each shard's exact bytes and index; this writes them with
``shards.json`` and the view's statistics (``stages/shards/format.py``). ``actor-pkl`` writes the
``actor`` view (or any view with ``poses``, ``joints3d`` and ``y``) as ACTOR's
``humanact12poses.pkl`` layout: a dict of lists ``poses`` (T, 72) axis-angle, ``joints3D``
(T, J, 3) and ``y``, in sorted clip order, pickle protocol 4 (deterministic bytes).
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np


def export_shards(ws: Any, view: str, out: Path, overwrite: bool = False) -> dict[str, Any]:
    """Write the shard set of ``view`` from the workspace's outputs to the folder ``out``."""
    from stages.shards.format import write_shard_set

    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} exists and is not empty (pass --overwrite to replace it)")
    shards = ws.read_outputs(f"{view}_shards")
    sets = ws.read_outputs(f"{view}_shard_set")
    if not shards or "*" not in sets:
        raise ValueError(f"no shards of view {view!r} in this workspace: run its DAG first "
                         f"(stage {view}_shards has {len(shards)} outputs)")
    shard_set = sets["*"]
    splits: dict[str, list[tuple[bytes, dict]]] = {}
    for group in sorted(shards):
        rec = shards[group]
        splits.setdefault(group.split("/", 1)[0], []).append((rec["data"].tobytes(), rec["index"]))
    stats = {k: v for k, v in shard_set.items() if k != "manifest"}
    manifest = write_shard_set(out, shard_set["manifest"]["dataset"], splits, stats or None)
    return {"path": str(out), "splits": {s: len(v) for s, v in manifest["splits"].items()},
            "samples": manifest["samples"]}


def export_actor_pickle(ws: Any, view: str, out: Path, split: str | None = None, source: str | None = None,
                        overwrite: bool = False) -> dict[str, Any]:
    """ACTOR's pickle of the samples of ``view`` (all splits or one; all sources or one, e.g.
    ``humanact12`` for ``humanact12poses.pkl``)."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (pass --overwrite to replace it)")
    samples = ws.read_outputs(f"{view}_samples")
    chosen = [c for c in sorted(samples) if split is None or c.split("/", 1)[0] == split]
    if source is not None:
        chosen = [c for c in chosen if samples[c]["meta"].get("source") == source]
    if not chosen:
        raise ValueError(f"no samples of view {view!r}" + (f" in split {split!r}" if split else "") +
                         (f" from source {source!r}" if source else "") + ": run its DAG first")
    poses, joints, ys = [], [], []
    for child in chosen:
        rec = samples[child]
        missing = [k for k in ("poses", "joints3d") if k not in rec] + ([] if "y" in rec["meta"] else ["meta.y"])
        if missing:
            raise ValueError(f"view {view!r} sample {child}: no {', '.join(missing)} for an ACTOR pickle")
        poses.append(np.asarray(rec["poses"], np.float32))
        joints.append(np.asarray(rec["joints3d"], np.float32))
        ys.append(int(rec["meta"]["y"]))
    data = {"poses": poses, "joints3D": joints, "y": ys}  # ACTOR's key names
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(pickle.dumps(data, protocol=4))
    os.replace(tmp, out)
    return {"path": str(out), "clips": len(ys)}
