"""A workspace: a ``pipeline.toml``, its store, and the DAG it runs.

Shared by every command: loads the config and DAG, binds params, computes each stage's
static key, scans sources, and builds the planner's view of what exists.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Iterator, Mapping
from typing import Any

from .cas import BlobStore
from .codedigest import digest_session
from .config import Config, find_config, load_config
from .dag import Dag, known_source_names, known_stage_names, load_dag
from .environment import environment, environment_digest
from .errors import ConfigError
from .keys import StaticKey, static_key
from .manifest import Manifest
from .params import bind_params
from .planner import PENDING, Availability, Planner, StagePlan, derived_roots, empty_reason, paused_gc
from .scan import scan_source
from .source_files import ScanResult


CODE_DIGEST_CACHE = "code-digests.json"


class StageOutputs(Mapping):
    """A stage's outputs, decoded on access: what export commands and notebooks read."""

    def __init__(self, stage: str, digests: dict[str, str], blobs: BlobStore):
        self.stage = stage
        self.digests = dict(sorted(digests.items()))
        self._blobs = blobs

    def __getitem__(self, clip: str) -> Any:
        from .codec import decode

        return decode(self._blobs.get(self.digests[clip]))

    def __iter__(self) -> Iterator[str]:
        return iter(self.digests)

    def __len__(self) -> int:
        return len(self.digests)


@dataclass
class Workspace:
    config: Config

    @classmethod
    def open(cls, where: Path | str | None = None) -> "Workspace":
        """Open the workspace whose ``pipeline.toml`` is ``where`` (a file or a folder) or above cwd."""
        path = Path(where) if where is not None else Path.cwd()
        config_path = path if path.is_file() else find_config(path)
        return cls(load_config(config_path))

    @property
    def store(self) -> Path:
        return self.config.store

    @functools.cached_property
    def blobs(self) -> BlobStore:
        """The blob store: ``<store>/cas``, or ``store.blobs`` (a path or fsspec URL)."""
        if not self.config.blobs:
            return BlobStore(self.store)
        from .storage import open_blob_store

        return open_blob_store(self.config.blob_location)  # type: ignore[return-value]

    @property
    def manifest_path(self) -> Path:
        return self.store / "manifest.sqlite"

    def manifest(self, readonly: bool = False) -> Manifest:
        if readonly and not self.manifest_path.exists():
            raise ConfigError(f"{self.store}: no manifest yet (run 'motionpipe run' first)")
        return Manifest(self.manifest_path, readonly=readonly)

    def read_outputs(self, stage: str) -> "StageOutputs":
        """The current outputs of ``stage`` as a lazy mapping clip id -> decoded value (sorted)."""
        manifest = self.manifest(readonly=True)
        try:
            digests = manifest.outputs(stage)
        finally:
            manifest.close()
        return StageOutputs(stage, digests, self.blobs)

    def stage_note(self, stage: str) -> str:
        """The note the last run left on ``stage`` ("nothing to do (source x not configured)"), or "".
        Commands that find a stage without outputs say this instead of "run it first"."""
        if not self.manifest_path.exists():
            return ""
        manifest = self.manifest(readonly=True)
        try:
            return manifest.stage_notes().get(stage, "")
        finally:
            manifest.close()

    def import_paths(self) -> list[str]:
        paths = [str(p) for p in self.config.python_path]
        for entry in reversed(paths):
            if entry not in sys.path:
                sys.path.insert(0, entry)
        return paths

    def load_dag(self, name: str | None = None) -> Dag:
        spec = name or self.config.dag
        if not spec:
            raise ConfigError(f"{self.config.path.name}: run.dag is not set and no --dag was given")
        self.import_paths()
        dag = load_dag(spec)
        name = self.config.path.name
        for src, source in dag.sources.items():
            if src not in self.config.sources and not source.optional:
                raise ConfigError(f"{name}: sources.{src}.path is missing (DAG {dag.name!r} reads source {src!r})")
        unknown = sorted(set(self.config.sources) - set(dag.sources))
        if unknown:  # one toml may serve several DAGs; a name that none reads is a typo
            known = known_source_names(spec)
            for src in unknown:
                if src not in known:
                    raise ConfigError(f"{name}: sources.{src}: no DAG reads a source {src!r} "
                                      f"(DAG {dag.name!r} reads: {', '.join(sorted(dag.sources))})")
        return dag

    def bind_params(self, dag: Dag, spec: str | None = None) -> dict[str, Any]:
        """Bound params of every stage of ``dag``. Tables for stages of other DAGs (one toml often
        serves several) are left alone; a table naming no stage of any DAG is an error."""
        name = self.config.path.name
        others = [s for s in self.config.params if s not in dag.stage_map]
        if others:
            known = known_stage_names(spec or self.config.dag or dag.name)
            for stage_name in others:
                if stage_name not in known:
                    raise ConfigError(f"{name}: params.{stage_name}: no DAG has a stage {stage_name!r} "
                                      f"(DAG {dag.name!r} has: {', '.join(dag.stage_map)})")
        bound: dict[str, Any] = {}
        for st in dag.stages:
            table = self.config.params.get(st.name, {})
            if st.params is None:
                if table:
                    raise ConfigError(f"{name}: params.{st.name}: stage {st.name!r} takes no parameters")
                bound[st.name] = None
            else:
                bound[st.name] = bind_params(st.params, table, f"{name}: params.{st.name}")
        return bound

    def static_keys(self, dag: Dag, params: dict[str, Any]) -> dict[str, StaticKey]:
        """Every stage's static key; code digests are computed in one session whose parse results
        persist in ``<store>/code-digests.json`` (a cache: deleting it costs one slower run)."""
        env = environment(self.config.env_libraries)
        env_d = environment_digest(env)
        with digest_session(self.store / CODE_DIGEST_CACHE):
            return {st.name: static_key(st, params[st.name], env, env_d) for st in dag.stages}

    def scan(self, dag: Dag, manifest: Manifest) -> dict[str, ScanResult]:
        """Every source of ``dag``; an optional source left out of the toml has no clips."""
        with paused_gc():
            return {name: (scan_source(src, self.config.sources[name], manifest.source_memo(name))
                           if name in self.config.sources else ScanResult({}, [], [], 0))
                    for name, src in sorted(dag.sources.items())}

    def source_availability(self, dag: Dag, scans: dict[str, ScanResult]) -> dict[str, Availability]:
        """What each source offers: its files; an unconfigured one has nothing to do (or, when
        supplementary, is an empty set); a configured one without files says so."""
        avail: dict[str, Availability] = {}
        for name, scan in scans.items():
            source = dag.sources[name]
            if name not in self.config.sources:
                avail[name] = (Availability(is_source=True, supplementary=True) if source.supplementary else
                               Availability.idle(frozenset({name}), is_source=True))
                continue
            avail[name] = Availability(files=scan.files, is_source=True)
            if not scan.files:
                avail[name].empty_reason = (f"source {name} has no file matching {source.pattern!r} in "
                                            f"{self.config.sources[name]}")
        return avail


def stage_availability(plan: StagePlan, upstream: dict[str, Availability]) -> Availability:
    """What a planned (not executed) stage will offer downstream: pending digests for stale units."""
    if plan.idle:
        return Availability.idle(plan.idle)
    out = Availability(digests=dict(plan.fresh_outputs))
    children = dict(plan.fresh_parents)
    for u in plan.units:
        outputs = u.cached_outputs if u.state == "cached" else u.previous_outputs
        children.update((clip, u.unit) for clip, _ in outputs)
        if u.state == "fresh":  # global and group units
            out.digests.update(dict(u.previous_outputs))
        elif u.state == "cached":
            out.digests.update(dict(u.cached_outputs))
        elif u.state == "stale":
            if plan.stage.expand and not u.previous_outputs:
                out.incomplete = True
            for clip, _ in (u.previous_outputs if plan.stage.expand else [(u.unit, "")]):
                out.digests[clip] = PENDING + u.key
        else:  # quarantined, blocked, missing
            for clip, _ in (u.previous_outputs if plan.stage.expand else [(u.unit, "")]):
                out.unavailable[clip] = u.state if not u.reason else f"{u.state} ({u.reason})"
    out.roots = derived_roots(plan.stage, upstream, children)
    if not out.digests and not out.incomplete:
        lost = {u.unit: u.state for u in plan.units if u.state in ("quarantined", "blocked", "missing")}
        out.empty_reason = empty_reason(plan.stage, len(plan.units) + len(plan.fresh_units), lost, upstream)
    return out


def plan_all(ws: Workspace, dag: Dag, stages: list[str] | None = None, clip_glob: str | None = None,
             retry_quarantined: bool = False, spec: str | None = None) -> list[StagePlan]:
    """Dry-run planning of every selected stage (nothing is executed or written)."""
    params = ws.bind_params(dag, spec)
    statics = ws.static_keys(dag, params)
    # Before the first run there is no manifest: plan against an empty in-memory one (writes nothing).
    manifest = ws.manifest(readonly=True) if ws.manifest_path.exists() else Manifest(":memory:")
    try:
        scans = ws.scan(dag, manifest)
        avail = ws.source_availability(dag, scans)
        planner = Planner(manifest, ws.blobs, set(dag.sources), clip_glob, retry_quarantined)
        plans = []
        with paused_gc():
            for st in (dag.upstream(stages) if stages else dag.stages):
                plan = planner.plan_stage(st, statics[st.name], params[st.name], avail)
                avail[st.name] = stage_availability(plan, avail)
                plans.append(plan)
        return plans
    finally:
        manifest.close()
