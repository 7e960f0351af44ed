"""``motionpipe verify --rebuild``: recompute a sample of up-to-date units and compare digests.

A reproducible build promises that the same inputs give the same bytes. This check takes the
current outputs of every stage, picks a deterministic sample of units (the lowest sha256 of
``stage/unit``: the same sample on every machine, spread over the whole dataset), executes each
again in this process from the stored inputs, and compares the digests of what it produces with
the recorded ones. Nothing is written: the recomputed bytes are hashed, not stored.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

from .cas import BlobStore
from .dag import Dag
from .planner import Planner, StagePlan, paused_gc
from .worker import Item, limit_threads, run_item
from .workspace import Workspace, stage_availability


class _HashingStore:
    """Reads from the real store; ``put`` only hashes (a rebuild check writes nothing)."""

    def __init__(self, store: BlobStore):
        self._store = store

    def get(self, digest: str) -> bytes:
        return self._store.get(digest)

    def put(self, data: bytes) -> str:
        return hashlib.sha256(data).hexdigest()


@dataclass
class RebuildReport:
    checked: int = 0
    mismatches: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # stages with stale units (run first)

    @property
    def ok(self) -> bool:
        return not self.mismatches and not self.failures


def _sample(units: list[str], stage: str, k: int) -> list[str]:
    if k <= 0 or len(units) <= k:
        return sorted(units)
    rank = sorted(units, key=lambda u: hashlib.sha256(f"{stage}/{u}".encode()).hexdigest())
    return sorted(rank[:k])


def _fresh_units(plan: StagePlan) -> list[str]:
    return list(plan.fresh_units) + [u.unit for u in plan.units if u.state == "fresh"]


def verify_rebuild(ws: Workspace, dag: Dag, per_stage: int = 3, stages: list[str] | None = None,
                   spec: str | None = None, progress: Any = None) -> RebuildReport:
    """Recompute up to ``per_stage`` up-to-date units of every (selected) stage; see the module doc."""
    limit_threads()
    params = ws.bind_params(dag, spec)
    statics = ws.static_keys(dag, params)
    report = RebuildReport()
    manifest = ws.manifest(readonly=True)
    store = _HashingStore(ws.blobs)
    try:
        scans = ws.scan(dag, manifest)
        avail = ws.source_availability(dag, scans)
        planner = Planner(manifest, ws.blobs, set(dag.sources))
        if stages:
            dag.upstream(stages)  # unknown names are an error
        for st in dag.stages:
            with paused_gc():
                plan = planner.plan_stage(st, statics[st.name], params[st.name], avail)
            avail[st.name] = stage_availability(plan, avail)
            if stages and st.name not in stages:
                continue
            if any(u.state not in ("fresh", "quarantined", "blocked", "missing") for u in plan.units):
                report.skipped.append(st.name)
                continue
            chosen = _sample(_fresh_units(plan), st.name, per_stage)
            if not chosen:
                continue
            if st.granularity == "clip":
                detailed, _ = planner._clip_units(st, avail, chosen)
            else:
                detailed = [u for u in plan.units if u.unit in set(chosen)]
            recorded = manifest.outputs_by_unit(st.name)
            for u in detailed:
                result = run_item(st, params[st.name], store, Item(u.unit, "", u.inputs))  # type: ignore[arg-type]
                report.checked += 1
                if progress is not None:
                    progress(st.name, u.unit)
                if not result.ok:
                    report.failures.append(f"{st.name} {u.unit}: {result.error_type}: {result.message}")
                    continue
                got = sorted((clip, digest) for clip, digest, *_ in result.outputs)
                want = sorted(recorded.get(u.unit, []))
                if got != want:
                    diff = [f"{c}: recorded {d[:12]}" for c, d in want if (c, d) not in got]
                    diff += [f"{c}: rebuilt {d[:12]}" for c, d in got if (c, d) not in want]
                    report.mismatches.append(f"{st.name} {u.unit}: different bytes ({'; '.join(diff)})")
    finally:
        manifest.close()
    return report
