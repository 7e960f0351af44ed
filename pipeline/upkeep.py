"""Read-side commands: status, explain (lineage), verify, gc, quarantine records."""

from __future__ import annotations

import json
import re
from typing import Any

from .errors import ConfigError, MotionpipeError
from .lock import StoreLock
from .progress import Reporter
from .workspace import Workspace

_HEX = re.compile(r"^[0-9a-f]{8,64}$")
SET_INPUTS_SHOWN = 2  # inputs followed per clip-set action (statistics, groups) in text output


def status(ws: Workspace) -> dict[str, Any]:
    m = ws.manifest(readonly=True)
    try:
        db = m.db
        stages: dict[str, dict[str, Any]] = {}
        for stage, st, n in db.execute("SELECT stage, status, COUNT(*) FROM heads GROUP BY stage, status"):
            entry = stages.setdefault(stage, {"stage": stage, "ok": 0, "quarantined": 0, "outputs": 0})
            entry[st] = n
        for stage, n in db.execute("SELECT stage, COUNT(*) FROM outputs GROUP BY stage"):
            stages.setdefault(stage, {"stage": stage, "ok": 0, "quarantined": 0, "outputs": 0})["outputs"] = n
        for stage, note in m.stage_notes().items():  # e.g. nothing to do (source x not configured)
            stages.setdefault(stage, {"stage": stage, "ok": 0, "quarantined": 0, "outputs": 0})["note"] = note
        cur = db.execute("SELECT * FROM runs ORDER BY run_id DESC LIMIT 1")
        row = cur.fetchone()
        last = dict(zip([c[0] for c in cur.description], row)) if row else None
        nblobs, nbytes = db.execute("SELECT COUNT(*), COALESCE(SUM(nbytes), 0) FROM artifacts").fetchone()
        return {"store": str(ws.store), "stages": [stages[k] for k in sorted(stages)], "last_run": last,
                "blobs": nblobs, "blob_bytes": nbytes}
    finally:
        m.close()


def _resolve_digest(db: Any, prefix: str) -> str | None:
    for table, col in (("action_outputs", "digest"), ("source_files", "digest")):
        rows = db.execute(f"SELECT DISTINCT {col} FROM {table} WHERE {col} >= ? AND {col} < ? LIMIT 2",
                          (prefix, prefix + "g")).fetchall()
        if len(rows) > 1:
            raise MotionpipeError(f"digest prefix {prefix} is ambiguous; give more characters")
        if rows:
            return rows[0][0]
    return None


def _producer(db: Any, digest: str, stage: str | None) -> tuple[str, str, str, str, str] | None:
    """The action that produced ``digest`` (in ``stage`` when known), preferring current heads."""
    sql = ("SELECT a.key, a.stage, a.unit, a.stage_version, o.clip FROM action_outputs o "
           "JOIN actions a ON a.key=o.key LEFT JOIN heads h ON h.key=a.key WHERE o.digest=?")
    args: tuple[str, ...] = (digest,)
    if stage is not None:
        sql, args = sql + " AND a.stage=?", (digest, stage)
    return db.execute(sql + " ORDER BY h.key IS NULL, a.run_id DESC LIMIT 1", args).fetchone()


def _node(db: Any, digest: str | None, ref: str | None, sources: set[str], seen: frozenset[str],
          full: bool, depth: int = 0) -> dict[str, Any]:
    if digest is None:
        return {"kind": "none"}
    if ref in sources:
        src = db.execute("SELECT rel FROM source_files WHERE source=? AND digest=? ORDER BY rel LIMIT 1",
                         (ref, digest)).fetchone()
        return {"kind": "source", "source": ref, "rel": src[0] if src else "?", "digest": digest}
    producer = _producer(db, digest, ref)
    if producer is None:
        return {"kind": "unknown", "digest": digest}
    key, stage, unit, version, clip = producer
    node: dict[str, Any] = {"kind": "action", "stage": stage, "unit": unit, "clip": clip, "digest": digest,
                            "key": key, "version": version, "inputs": []}
    if key in seen or depth > 64:
        return node
    rows = db.execute("SELECT port, clip, ref, digest FROM action_inputs WHERE key=? ORDER BY port, clip",
                      (key,)).fetchall()
    shown = rows if full or len(rows) <= SET_INPUTS_SHOWN + 1 else rows[:SET_INPUTS_SHOWN]
    for port, in_clip, in_ref, in_digest in shown:
        node["inputs"].append({"port": port, "clip": in_clip,
                               "node": _node(db, in_digest, in_ref, sources, seen | {key}, full, depth + 1)})
    if len(shown) < len(rows):
        node["more_inputs"] = len(rows) - len(shown)
    return node


def _stages_in(node: dict[str, Any]) -> set[str]:
    found = {node["stage"]} if node.get("kind") == "action" else set()
    for child in node.get("inputs", []):
        found |= _stages_in(child["node"])
    return found


def explain(ws: Workspace, target: str, full: bool = False) -> dict[str, Any]:
    """Lineage back to the source files, for a clip id (its most downstream outputs) or a digest.

    Clip-set actions (global, group) show their first inputs only unless ``full``.
    """
    m = ws.manifest(readonly=True)
    try:
        db = m.db
        sources = {s for (s,) in db.execute("SELECT DISTINCT source FROM source_files")}
        found = db.execute("SELECT stage, digest FROM outputs WHERE clip=? ORDER BY stage", (target,)).fetchall()
        if not found and _HEX.match(target):
            digest = _resolve_digest(db, target)
            found = [(None, digest)] if digest else []
        if not found:
            raise MotionpipeError(f"no clip or digest {target!r} in {ws.manifest_path}")
        trees = [_node(db, digest, stage, sources, frozenset(), full) for stage, digest in found]
        # Keep only the most downstream outputs: those no other tree already contains.
        inner = [_stages_in(t) - {t.get("stage")} for t in trees]
        roots = [t for t in trees if not any(t.get("stage") in s for s in inner)]
        return {"target": target, "roots": roots}
    finally:
        m.close()


def verify(ws: Workspace, repair: bool = False, reporter: Reporter | None = None) -> tuple[list[str], int]:
    """Re-hash every blob; check every referenced output exists. Returns (problems, blobs checked).

    With ``repair``, corrupt blobs are deleted (under the run lock) so the next run rebuilds them.
    """
    blobs = ws.blobs
    problems: list[str] = []
    m = ws.manifest(readonly=True)
    try:
        users: dict[str, list[str]] = {}
        for stage, clip, digest in m.db.execute("SELECT stage, clip, digest FROM outputs ORDER BY stage, clip"):
            users.setdefault(digest, []).append(f"{stage}:{clip}")
    finally:
        m.close()
    stored = blobs.digests()
    stored_set = set(stored)
    reporter = reporter or Reporter()
    reporter.stage_start("verify", len(stored), 0)
    for i, digest in enumerate(stored, 1):
        if i % 256 == 0 or i == len(stored):
            reporter.advance("verify", 256 if i % 256 == 0 else i % 256)
        actual = blobs.verify(digest)
        if actual is not None:
            who = ", ".join(users.get(digest, [])[:3]) or "no current output"
            problems.append(f"CORRUPT {blobs.path(digest)}: bytes hash to {actual} (used by {who})")
            if repair:
                with StoreLock(ws.store) as lock:
                    lock.acquire("motionpipe verify --repair")
                    blobs.delete(digest)
                problems[-1] += "; deleted, the next run rebuilds it"
    for digest, who in sorted(users.items()):
        if digest not in stored_set:
            problems.append(f"MISSING blob {digest} (used by {', '.join(who[:3])}); the next run rebuilds it")
    reporter.stage_end("verify", {"blobs": len(stored), "problems": len(problems)})
    return problems, len(stored)


SHARED_GRACE_S = 3600.0  # gc keeps blobs this young when other workspaces share the blob store


def gc(ws: Workspace, dry_run: bool = False, forget: tuple[str, ...] = (),
       grace: float = SHARED_GRACE_S) -> tuple[int, int]:
    """Delete blobs no current output references (under the run lock). ``forget``: stages the
    workspace's DAG no longer defines whose outputs are dropped first (see :func:`orphan_stages`).

    A blob store shared by several workspaces (the same ``store.blobs`` folder or bucket) is safe:
    each run publishes the digests its workspace references under ``refs/``, and gc keeps every
    digest any workspace published, plus, when there are others, every blob younger than ``grace``
    seconds (another workspace's run may be writing blobs it has not published yet)."""
    lock = StoreLock(ws.store)
    lock.acquire("motionpipe gc")
    try:
        m = ws.manifest()
        try:
            if forget:
                orphans = orphan_stages(ws, m)
                defined = [s for s in forget if s not in orphans]
                if defined:
                    raise ConfigError(f"gc --forget-stage: {', '.join(defined)} has no outputs or is a stage of "
                                      f"the workspace's DAG (only stages it no longer defines can be forgotten)")
                if not dry_run:
                    for stage in forget:
                        m.forget_stage(stage)
            rows = m.db.execute("SELECT stage, digest FROM outputs").fetchall()
            keep = {d for stage, d in rows if not (dry_run and stage in forget)}
            blobs = ws.blobs
            name = m.workspace_id()
            if not dry_run:
                blobs.write_refs(name, keep)
            others, theirs = blobs.read_refs(exclude=name)
            keep |= theirs
            if others and grace > 0:
                keep |= blobs.recent(grace)
            garbage = [d for d in blobs.digests() if d not in keep]
            freed = 0
            for d in garbage:
                freed += blobs.path(d).stat().st_size if dry_run else blobs.delete(d)
            if not dry_run:
                blobs.clear_tmp()
            return len(garbage), freed
        finally:
            m.close()
    finally:
        lock.release()


def orphan_stages(ws: Workspace, manifest: Any = None) -> dict[str, int]:
    """Stages with outputs in the store that the workspace's DAG does not define (renamed or
    removed stages): stage -> output count. Their blobs stay until ``gc --forget-stage``."""
    m = manifest or ws.manifest(readonly=True)
    try:
        known = {st.name for st in ws.load_dag(None).stages}
        return {stage: n for stage, n in m.stages_with_outputs().items() if stage not in known}
    finally:
        if manifest is None:
            m.close()


def quarantine_list(ws: Workspace) -> list[dict[str, Any]]:
    m = ws.manifest(readonly=True)
    try:
        rows = m.db.execute("SELECT stage, unit, error_type, message, run_id FROM quarantine ORDER BY stage, unit")
        return [{"stage": s, "clip": u, "error_type": e, "message": msg, "run_id": r} for s, u, e, msg, r in rows]
    finally:
        m.close()


def quarantine_show(ws: Workspace, clip: str, stage: str | None = None) -> dict[str, Any]:
    m = ws.manifest(readonly=True)
    try:
        sql = "SELECT stage, unit, key, run_id, error_type, message, traceback, inputs FROM quarantine WHERE unit=?"
        args: tuple[str, ...] = (clip,)
        if stage:
            sql, args = sql + " AND stage=?", (clip, stage)
        rows = m.db.execute(sql + " ORDER BY stage", args).fetchall()
    finally:
        m.close()
    if not rows:
        raise MotionpipeError(f"clip {clip!r} is not quarantined" + (f" in stage {stage!r}" if stage else ""))
    if len(rows) > 1:
        raise MotionpipeError(f"clip {clip!r} is quarantined in stages {', '.join(r[0] for r in rows)}; "
                              f"pass --stage")
    s, u, key, run_id, etype, msg, tb, inputs = rows[0]
    return {"stage": s, "clip": u, "key": key, "run_id": run_id, "error_type": etype, "message": msg,
            "traceback": tb, "inputs": json.loads(inputs)}
