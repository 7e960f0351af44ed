"""Gather the numbers of a workspace report from its manifest and stage outputs (read only).

Stages are found by the schema name the manifest records for their current actions: ``clip``
(canonical clip records: frames, fps, actors, labels), ``shard`` / ``*_shard_set`` (shard sets),
``preview`` and ``eval_metrics``. Every list is sorted (stage order, then clip id), so the same
store gives the same report.
"""

from __future__ import annotations

import io
import json
import statistics
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import MotionpipeError
from schemas.clip import CLIP_SCHEMA
from stages.report.errors import ReportError

PREVIEW_SCHEMA = "preview"
EVAL_SCHEMA = "eval_metrics"
SHARD_SET_SUFFIX = "_shard_set"
RUN_STATS_NOTE = ("per-stage counts and times come from the manifest's run_stages table (every run); "
                  "'last run' is the latest run that planned the stage")


@dataclass
class Report:
    """The report's numbers (plain JSON data) and the binary files it ships (previews, eval plots)."""

    data: dict[str, Any]
    assets: dict[str, bytes] = field(default_factory=dict)


def _clip_meta(blobs: Any, digest: str) -> tuple[dict[str, Any], tuple[int, ...]]:
    """The JSON metadata and the ``joints`` shape of a stored clip record, without decoding arrays
    (a local blob is read in place; a remote one is fetched)."""
    import numpy as np

    path = blobs.path(digest)
    with zipfile.ZipFile(path if isinstance(path, Path) else io.BytesIO(blobs.get(digest))) as zf:
        meta = json.loads(zf.read("__json__.json"))["meta"]
        with zf.open("joints.npy") as f:
            version = np.lib.format.read_magic(f)
            reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, _ = reader(f)
    return meta, tuple(int(n) for n in shape)


def stage_schemas(db: Any) -> dict[str, str]:
    """stage -> schema name of its current actions (the latest one when several)."""
    rows = db.execute("SELECT a.stage, a.schema FROM heads h JOIN actions a ON a.key=h.key "
                      "ORDER BY a.stage, a.run_id, a.schema")
    return {stage: schema for stage, schema in rows}


def _run_spec(command: str, name: str) -> str:
    """The DAG a recorded run loaded: its ``--dag`` argument (a module path, say), else the DAG's name."""
    import shlex

    try:
        words = shlex.split(command)
    except ValueError:
        return name
    for i, word in enumerate(words):
        if word == "--dag" and i + 1 < len(words):
            return words[i + 1]
        if word.startswith("--dag="):
            return word[len("--dag="):]
    return name


def stage_order(ws: Any, db: Any, spec: str | None, notes: list[str]) -> tuple[list[str], dict[str, Any]]:
    """Stages in DAG order (``spec`` first, then the other DAGs the runs used), then the rest by
    name; with the loaded Stage objects. ``spec`` must load; another DAG that does not is noted."""
    specs = [spec or ws.config.dag] + [_run_spec(command, name) for command, name in
                                       db.execute("SELECT command, dag FROM runs ORDER BY run_id")]
    order: list[str] = []
    declared: dict[str, Any] = {}
    for i, name in enumerate(dict.fromkeys(s for s in specs if s)):
        try:
            dag = ws.load_dag(name)
        except (MotionpipeError, ImportError) as exc:
            if i == 0:
                raise
            notes.append(f"DAG {name!r} of an earlier run does not load ({exc}); its stages are listed by name")
            continue
        for st in dag.stages:
            if st.name not in declared:
                declared[st.name] = st
                order.append(st.name)
    known = {s for (s,) in db.execute("SELECT DISTINCT stage FROM heads")}
    return order + sorted(known - set(order)), declared


def _label_key(meta: dict[str, Any]) -> tuple[str, ...]:
    return tuple(sorted({lab["space"] for lab in meta.get("labels", [])}))


def clip_sources(ws: Any, db: Any, order: list[str], schemas: dict[str, str],
                 source_names: set[str]) -> list[dict[str, Any]]:
    """One entry per stage whose outputs are clip records. ``detail`` marks the first stage (in DAG
    order) of each (source, label spaces) pair: the report draws its classes and lengths."""
    entries = []
    seen: set[tuple[Any, ...]] = set()
    for stage in order:
        if schemas.get(stage) != CLIP_SCHEMA.name:
            continue
        refs = sorted({r for (r,) in db.execute(
            "SELECT DISTINCT i.ref FROM heads h JOIN action_inputs i ON i.key=h.key WHERE h.stage=?", (stage,))})
        clips = []
        for clip, digest in sorted(db.execute("SELECT clip, digest FROM outputs WHERE stage=?", (stage,))):
            try:
                meta, shape = _clip_meta(ws.blobs, digest)
            except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
                raise ReportError(f"stage {stage} clip {clip}: cannot read its record {ws.blobs.path(digest)} "
                                  f"({exc}); run 'motionpipe verify'") from None
            clips.append((clip, meta, shape))
        entries.append(_source_entry(stage, refs, clips, source_names, seen))
    return entries


def _counts(values: list[Any]) -> list[list[Any]]:
    out: dict[Any, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return [[k, out[k]] for k in sorted(out)]


def _source_entry(stage: str, refs: list[str], clips: list[tuple[str, dict, tuple]], source_names: set[str],
                  seen: set[tuple[Any, ...]]) -> dict[str, Any]:
    frames = [shape[1] for _, _, shape in clips]
    metas = [meta for _, meta, _ in clips]
    sources = sorted({m["source"] for m in metas})
    spaces = sorted({s for m in metas for s in _label_key(m)})
    key = (tuple(sources), tuple(spaces))
    detail = bool(clips) and key not in seen
    seen.add(key)
    entry: dict[str, Any] = {
        "stage": stage, "sources": sources, "reads": refs, "reader": any(r in source_names for r in refs),
        "clips": len(clips), "frames_total": int(sum(frames)),
        "frames_min": min(frames, default=0), "frames_median": float(statistics.median(frames)) if frames else 0.0,
        "frames_max": max(frames, default=0), "fps": _counts([float(m["fps"]) for m in metas]),
        "actors": _counts([shape[0] for _, _, shape in clips]), "label_spaces": spaces, "detail": detail,
        "lengths": frames, "space": None, "classes": [], "unlabelled": 0}
    # The class of a clip: its first label (readers put the coarse label space first).
    primary = next((m["labels"][0]["space"] for m in metas if m.get("labels")), None)
    entry["space"] = primary
    classes: dict[tuple[Any, str], list[int]] = {}
    for (_, meta, shape) in clips:
        label = next((lab for lab in meta.get("labels", []) if lab["space"] == primary), None)
        if label is None:
            entry["unlabelled"] += 1
            continue
        classes.setdefault((label["id"], str(label["name"])), []).append(shape[1])
    for (cid, name), lengths in sorted(classes.items(), key=lambda kv: (str(type(kv[0][0])), kv[0])):
        entry["classes"].append({"id": cid, "name": name, "clips": len(lengths),
                                 "mean_frames": float(sum(lengths)) / len(lengths),
                                 "min_frames": min(lengths), "max_frames": max(lengths), "lengths": lengths})
    return entry


def _file_of(db: Any, digest: str | None, ref_hint: str | None, source_names: set[str]) -> str:
    """A readable name for an input digest: the source file it is, or the stage output it came from."""
    if digest is None:
        return "(absent)"
    row = db.execute("SELECT source, rel FROM source_files WHERE digest=? ORDER BY source, rel LIMIT 1",
                     (digest,)).fetchone()
    if row:
        return f"source {row[0]}: {row[1]}"
    row = db.execute("SELECT a.stage, o.clip FROM action_outputs o JOIN actions a ON a.key=o.key WHERE o.digest=? "
                     "ORDER BY a.stage, o.clip LIMIT 1", (digest,)).fetchone()
    return f"stage {row[0]}: {row[1]}" if row else f"{ref_hint or 'blob'} {digest[:16]}"


def quarantine(db: Any, source_names: set[str], max_files: int = 8) -> list[dict[str, Any]]:
    """Every quarantine record with its reason and the files it was reading."""
    out = []
    rows = db.execute("SELECT stage, unit, error_type, message, run_id, inputs FROM quarantine ORDER BY stage, unit")
    for stage, unit, etype, message, run_id, inputs in rows.fetchall():
        ports = json.loads(inputs).get("ports", {})
        files = [f"{port}: {_file_of(db, digest, port, source_names)}"
                 for port, clips in sorted(ports.items()) for _, digest in sorted(clips.items())]
        more = max(0, len(files) - max_files)
        out.append({"stage": stage, "unit": unit, "error_type": etype, "message": message, "run_id": run_id,
                    "files": files[:max_files], "more_files": more})
    return out


def stage_table(db: Any, order: list[str], schemas: dict[str, str], declared: dict[str, Any]) -> list[dict[str, Any]]:
    """Per stage: current units and outputs, the last run's counts and time, and totals over all runs."""
    heads: dict[str, dict[str, int]] = {}
    for stage, status, n in db.execute("SELECT stage, status, COUNT(*) FROM heads GROUP BY stage, status"):
        heads.setdefault(stage, {})[status] = n
    outputs = dict(db.execute("SELECT stage, COUNT(*) FROM outputs GROUP BY stage"))
    compute = dict(db.execute("SELECT a.stage, SUM(a.seconds) FROM heads h JOIN actions a ON a.key=h.key "
                              "GROUP BY a.stage"))
    last = {}
    for row in db.execute("SELECT stage, run_id, executed, cached, fresh, failed, seconds FROM run_stages "
                          "ORDER BY stage, run_id"):
        last[row[0]] = row[1:]
    totals = {s: r for s, *r in db.execute("SELECT stage, COUNT(*), SUM(executed), SUM(cached), SUM(seconds) "
                                           "FROM run_stages GROUP BY stage")}
    table = []
    for stage in order:
        st = declared.get(stage)
        run_id, executed, cached, fresh, failed, seconds = last.get(stage, (None, 0, 0, 0, 0, 0.0))
        runs, all_exec, all_cached, all_seconds = totals.get(stage, (0, 0, 0, 0.0))
        table.append({"stage": stage, "schema": schemas.get(stage, st.output.name if st else "?"),
                      "granularity": (st.granularity + (" expand" if st.expand else "")) if st else "?",
                      "ok": heads.get(stage, {}).get("ok", 0), "quarantined": heads.get(stage, {}).get("quarantined", 0),
                      "outputs": outputs.get(stage, 0), "compute_seconds": float(compute.get(stage) or 0.0),
                      "last_run": run_id, "executed": executed, "cached": cached, "fresh": fresh,
                      "cache_hits": cached + fresh, "failed": failed, "seconds": float(seconds),
                      "runs": runs, "executed_all": all_exec or 0, "cached_all": all_cached or 0,
                      "seconds_all": float(all_seconds or 0.0)})
    return table


def shard_sets(ws: Any, order: list[str], schemas: dict[str, str]) -> list[dict[str, Any]]:
    """Every current shard set: its shards with sizes and sha256 (what ``shards.json`` holds)."""
    out = []
    for stage in order:
        if not schemas.get(stage, "").endswith(SHARD_SET_SUFFIX):
            continue
        outs = ws.read_outputs(stage)
        if "*" not in outs:
            continue
        manifest = outs["*"]["manifest"]
        dataset = manifest.get("dataset", {})
        shards = [{"split": split, **entry} for split, entries in sorted(manifest.get("splits", {}).items())
                  for entry in entries]
        out.append({"stage": stage, "view": dataset.get("view", stage[: -len(SHARD_SET_SUFFIX)]),
                    "description": dataset.get("description", ""), "samples": manifest.get("samples", {}),
                    "bytes": sum(s["bytes"] for s in shards), "shards": shards})
    return out


def previews(ws: Any, order: list[str], schemas: dict[str, str], assets: dict[str, bytes]) -> list[dict[str, Any]]:
    """Preview stages (schema ``preview``, one unit per class): GIF and contact sheet per unit."""
    out = []
    for stage in order:
        if schemas.get(stage) != PREVIEW_SCHEMA:
            continue
        items = []
        for i, (unit, record) in enumerate(ws.read_outputs(stage).items()):
            meta = record.get("meta", {})
            gif, sheet = f"previews/{stage}/{i:03d}.gif", f"previews/{stage}/{i:03d}_sheet.png"
            assets[gif] = bytes(record["gif"].tobytes())
            assets[sheet] = bytes(record["sheet_png"].tobytes())
            items.append({"unit": unit, "label": str(meta.get("label") or unit), "class_id": meta.get("class_id"),
                          "clip": meta.get("clip"), "source": meta.get("source"), "frames": meta.get("frames"),
                          "fps": meta.get("fps"), "gif": gif, "sheet": sheet})
        out.append({"stage": stage, "items": items})
    return out


def evaluations(ws: Any, order: list[str], schemas: dict[str, str], assets: dict[str, bytes]) -> list[dict[str, Any]]:
    """Evaluation stages (schema ``eval_metrics``): scalar metrics and real vs generated length per class."""
    out = []
    for stage in order:
        if schemas.get(stage) != EVAL_SCHEMA:
            continue
        for i, (unit, record) in enumerate(ws.read_outputs(stage).items()):
            metrics = record.get("metrics", {})
            classes = sorted(metrics.get("length_analysis", {}).get("classes", []), key=lambda c: c["class_id"])
            entry = {"stage": stage, "unit": unit, "metrics": _metric_rows(metrics), "classes": classes,
                     "stage_plot": None}
            png = record.get("length_plot_png")
            if png is not None and png.size:
                entry["stage_plot"] = f"eval/{stage}_{i:03d}_stage_plot.png"
                assets[entry["stage_plot"]] = bytes(png.tobytes())
            out.append(entry)
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _metric_rows(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of an evaluation's metrics: top-level scalars (a ``skipped`` reason too), the stage that
    made the model / dataset / evaluator, and each ``metrics.metrics`` entry's mean, ci95 and n."""
    rows: list[dict[str, Any]] = []
    for key in ("model", "dataset", "evaluator"):
        value = metrics.get(key)
        if isinstance(value, dict):
            what = value.get("stage") or value.get("view") or value.get("kind") or value.get("source")
            if isinstance(what, (str, int)):
                rows.append({"name": key, "value": str(what)})
    for key, value in sorted(metrics.items()):
        if _is_number(value) or isinstance(value, str):
            rows.append({"name": key, "value": value})
    inner = metrics.get("metrics")
    for key, value in sorted(inner.items() if isinstance(inner, dict) else []):
        if isinstance(value, dict) and _is_number(value.get("mean")):
            rows.append({"name": key, "value": value["mean"], "ci95": value.get("ci95"), "n": value.get("n")})
        elif _is_number(value):
            rows.append({"name": key, "value": value})
    return rows


def collect(ws: Any, dag: str | None = None, clip: str | None = None) -> Report:
    """Everything the report shows, for the workspace ``ws`` (read only)."""
    from stages.report.lineage import annotate_shards, default_clip, lineage

    if not ws.manifest_path.exists():
        raise ReportError(f"{ws.store}: no manifest yet (run 'motionpipe run' first)")
    manifest = ws.manifest(readonly=True)
    try:
        db = manifest.db
        notes: list[str] = []
        order, declared = stage_order(ws, db, dag, notes)
        schemas = stage_schemas(db)
        source_names = {s for (s,) in db.execute("SELECT DISTINCT source FROM source_files")}
        source_names |= set(ws.config.sources)
        assets: dict[str, bytes] = {}
        cur = db.execute("SELECT * FROM runs ORDER BY run_id DESC LIMIT 1")
        row = cur.fetchone()
        last_run = dict(zip([c[0] for c in cur.description], row)) if row else None
        clip = clip or default_clip(db, schemas)
        data = {
            "workspace": str(ws.config.path), "store": str(ws.store), "dag": dag or ws.config.dag,
            "runs": db.execute("SELECT COUNT(*) FROM runs").fetchone()[0], "last_run": last_run, "notes": notes,
            "blobs": list(db.execute("SELECT COUNT(*), COALESCE(SUM(nbytes), 0) FROM artifacts").fetchone()),
            "sources": clip_sources(ws, db, order, schemas, source_names),
            "quarantine": quarantine(db, source_names),
            "stages": stage_table(db, order, schemas, declared), "run_stats_note": RUN_STATS_NOTE,
            "shard_sets": shard_sets(ws, order, schemas),
            "previews": previews(ws, order, schemas, assets),
            "evaluations": evaluations(ws, order, schemas, assets),
            "lineage": lineage(db, clip, order, source_names) if clip else None,
        }
        annotate_shards(data["lineage"], data["shard_sets"])
        return Report(data, assets)
    finally:
        manifest.close()
