"""``motionpipe export shards`` and ``motionpipe export actor-pkl``: a view's shards as files.

The ``<view>_shards`` outputs already hold each shard's exact bytes and index; this writes them with
``shards.json`` and the view's statistics (``stages/shards/format.py``). ``actor-pkl`` writes the
``actor`` views (any view with ``poses``, ``joints3d`` and ``y``) as ACTOR's
``humanact12poses.pkl`` layout: a dict of lists ``poses`` (T, 72) axis-angle, ``joints3D``
(T, J, 3) and ``y``, in sorted clip order, pickle protocol 4 (deterministic bytes), one dataset
per pickle.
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
        note = ws.stage_note(f"{view}_shard_set")
        if note:
            raise ValueError(f"no shards of view {view!r} in this workspace: {view}_shard_set had {note}")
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
                        overwrite: bool = False, dag: str | None = None) -> dict[str, Any]:
    """ACTOR's pickle of the samples of ``view`` from one dataset (all splits or one). A pickle holds
    one dataset, since ACTOR's loader reads one joint set: a view whose clips come from several
    sources (``actor``: ``humanact12_actor`` and ``uestc``) needs ``source``. ``dag``: the DAG that
    builds the view, named in the error when the view has no samples."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (pass --overwrite to replace it)")
    samples = ws.read_outputs(f"{view}_samples")
    note = ws.stage_note(f"{view}_samples") if not samples else ""
    if note:
        raise ValueError(f"no samples of view {view!r} in this workspace: {view}_samples had {note}")
    if not samples:
        hint = f"'motionpipe run --dag {dag}'" if dag else "its DAG"
        raise ValueError(f"no samples of view {view!r} in this workspace (stage {view}_samples is empty): "
                         f"run {hint} first, with the view's sources configured")
    metas = {child: samples[child]["meta"] for child in samples}
    counts: dict[str, int] = {}
    for meta in metas.values():
        counts[str(meta.get("source"))] = counts.get(str(meta.get("source")), 0) + 1
    listed = ", ".join(f"{name} ({n} clips)" for name, n in sorted(counts.items()))
    if source is None and len(counts) > 1:
        raise ValueError(f"view {view!r} holds clips of {len(counts)} sources: {listed}; an ACTOR pickle holds one "
                         f"dataset (ACTOR's loader reads one joint set), so pass --source with one of "
                         f"{', '.join(sorted(counts))}")
    if source is not None and source not in counts:
        raise ValueError(f"--source {source!r}: view {view!r} has no clips from it; valid --source values: {listed}")
    chosen = [c for c in sorted(metas) if (split is None or c.split("/", 1)[0] == split)
              and (source is None or metas[c].get("source") == source)]
    if not chosen:  # only --split can leave nothing now
        splits = sorted({c.split("/", 1)[0] for c in metas if source is None or metas[c].get("source") == source})
        raise ValueError(f"--split {split!r}: view {view!r} has no such clips" +
                         (f" from source {source!r}" if source else "") + f" (its splits: {', '.join(splits)})")
    poses, joints, ys = [], [], []
    for child in chosen:
        rec = samples[child]
        missing = [k for k in ("poses", "joints3d") if k not in rec] + ([] if "y" in rec["meta"] else ["meta.y"])
        if missing:
            raise ValueError(f"view {view!r} sample {child}: no {', '.join(missing)} for an ACTOR pickle")
        poses.append(np.asarray(rec["poses"], np.float32))
        joints.append(np.asarray(rec["joints3d"], np.float32))
        ys.append(int(rec["meta"]["y"]))
        if joints[-1].shape[1:] != joints[0].shape[1:]:
            raise ValueError(f"view {view!r}: sample {child} has joints3d {joints[-1].shape[1:]}, sample {chosen[0]} "
                             f"{joints[0].shape[1:]}; an ACTOR pickle needs one joint set")
    data = {"poses": poses, "joints3D": joints, "y": ys}  # ACTOR's key names
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(pickle.dumps(data, protocol=4))
    os.replace(tmp, out)
    return {"path": str(out), "clips": len(ys)}
