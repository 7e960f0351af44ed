"""The planner: current keys vs the manifest = which (stage, unit) pairs are stale, and why.

It works one stage at a time in DAG order, from what upstream currently provides
(``Availability``). ``motionpipe run`` executes a stage's stale units before planning the next
stage, so downstream keys see real upstream digests (and stop early when bytes did not
change). ``motionpipe plan`` plans every stage at once: inputs still to be rebuilt carry a
``pending:`` digest and their consumers are reported as stale because of them.
"""

from __future__ import annotations

import contextlib
import fnmatch
import gc
import hashlib
import inspect
import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator, Mapping

from .cas import BlobStore
from .codedigest import changed_files
from .digest import merkle_root
from .errors import DagError
from .keys import StaticKey, key_from_parts, quote, unit_key
from .manifest import SEPARATOR, Head, Manifest
from .source_files import SourceFile
from .stage import GLOBAL_UNIT, Stage
from .worker import Ref

PENDING = "pending:"


@dataclass
class Availability:
    """What one source or stage offers downstream right now."""

    files: dict[str, SourceFile] = field(default_factory=dict)  # sources only
    digests: dict[str, str] = field(default_factory=dict)  # clip -> digest (or pending:...)
    unavailable: dict[str, str] = field(default_factory=dict)  # clip -> why (quarantined, blocked)
    roots: dict[str, str] = field(default_factory=dict)  # clip -> the source clip it descends from
    incomplete: bool = False  # children of a stale expand unit are unknown until it runs
    is_source: bool = False
    absent: frozenset[str] = frozenset()  # unconfigured sources that leave this with nothing to do
    supplementary: bool = False  # an unconfigured supplementary source: an empty set readers run on
    empty_reason: str = ""  # why it has no clips, when it has none (for the error of a global reader)
    _source_digests: dict[str, str] | None = None

    @classmethod
    def idle(cls, sources: frozenset[str], is_source: bool = False) -> "Availability":
        """What an unconfigured source, or a stage it leaves with nothing to do, offers: no clips."""
        return cls(is_source=is_source, absent=sources, empty_reason=not_configured(sources))

    def root(self, clip: str) -> str:
        return self.roots.get(clip, clip)

    def digest_map(self) -> dict[str, str]:
        """clip -> content digest (for sources, built once from the file table)."""
        if not self.is_source:
            return self.digests
        if self._source_digests is None:
            self._source_digests = {clip: f.digest for clip, f in self.files.items()}
        return self._source_digests

    def ref(self, clip: str) -> Ref:
        if self.is_source:
            f = self.files[clip]
            return ("file", f.path, f.rel, f.digest)
        return ("blob", self.digests[clip])


@contextlib.contextmanager
def paused_gc() -> Iterator[None]:
    """No cyclic GC while planning: millions of small acyclic objects would trigger it for nothing."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def derived_roots(stage: Stage, upstream: dict[str, Availability], children: dict[str, str]) -> dict[str, str]:
    """The source clip each output of ``stage`` descends from (used by ``--clips``).

    A 1 -> 1 stage keeps its input's clip ids, so it shares the upstream mapping; an expand stage
    adds each child (``children``: child clip -> its unit); global and group outputs have none.
    """
    if stage.granularity != "clip":
        return {}
    prim = primary_availability(stage, upstream)
    if not stage.expand:
        return prim.roots
    roots = dict(prim.roots)
    roots.update((child, prim.root(unit)) for child, unit in children.items())
    return roots


def not_configured(sources: Iterable[str]) -> str:
    """``nothing to do (source a not configured)`` / ``(sources a, b not configured)``."""
    names = sorted(sources)
    return f"nothing to do (source{'s' if len(names) > 1 else ''} {', '.join(names)} not configured)"


def idle_sources(stage: Stage, avail: dict[str, Availability]) -> frozenset[str]:
    """The unconfigured sources that leave ``stage`` with nothing to do (empty: it has work).

    A stage is idle when an input it requires (a port not declared ``optional``, broadcast ones
    included) comes from an unconfigured source or an idle stage, or when every port that defines
    its units (the union ports of a clip stage) does."""
    union = stage.union_ports()
    absent: set[str] = set()
    for port, inp in stage.inputs.items():
        if not inp.optional and avail[inp.ref].absent:
            absent |= avail[inp.ref].absent
    if union and all(avail[stage.inputs[p].ref].absent for p in union):
        for p in union:
            absent |= avail[stage.inputs[p].ref].absent
    return frozenset(absent)


def empty_reason(stage: Stage, units: int, lost: dict[str, str], upstream: dict[str, Availability]) -> str:
    """Why a stage that ran (or was planned) offers no clips: its units failed or were blocked
    (``lost``: unit -> why), they produced nothing (a filter), or it had no units because its own
    input was empty."""
    if lost:
        unit, why = min(lost.items())
        return f"every clip of stage {stage.name} is quarantined or blocked ({len(lost)}; {unit}: {why})"
    if units:
        return f"stage {stage.name} produced no clips from its {units} unit{'s' if units > 1 else ''}"
    ports = stage.union_ports() or [p for p, i in stage.inputs.items() if not i.broadcast][:1]
    reasons = [upstream[stage.inputs[p].ref].empty_reason for p in ports]
    return "; ".join(r for r in reasons if r) or f"stage {stage.name} has no input clips"


def primary_availability(stage: Stage, avail: dict[str, Availability]) -> Availability:
    """What defines a clip stage's units: its primary port's upstream, or for a stage whose
    ports are all optional (``Stage.union_ports``) the union of its ports' clips."""
    ports = stage.union_ports()
    if not ports:
        return avail[stage.inputs[stage.primary_port()].ref]
    merged = Availability()
    for port in ports:
        up = avail[stage.inputs[port].ref]
        merged.digests.update((clip, "") for clip in (up.files if up.is_source else up.digests))
        merged.unavailable.update(up.unavailable)
        merged.roots.update(up.roots)
        merged.incomplete = merged.incomplete or up.incomplete
    merged.digests = dict(sorted(merged.digests.items()))
    return merged


@dataclass
class UnitPlan:
    unit: str
    state: str  # fresh | cached | stale | quarantined | blocked | missing
    reason: str = ""
    error_type: str = "MissingInput"  # what a 'missing' unit is recorded as (or EmptyInput)
    key: str = ""
    inputs: dict[str, Ref] = field(default_factory=dict)
    lineage: list[tuple[str, str, str, str | None]] = field(default_factory=list)  # (port, clip, ref, digest)
    cached_outputs: list[tuple[str, str]] = field(default_factory=list)
    previous_outputs: list[tuple[str, str]] = field(default_factory=list)


@dataclass
class StagePlan:
    """One stage's plan. Up-to-date units are kept apart, as plain ids and digests (the no-op
    path of a large dataset must stay cheap); ``units`` holds everything else."""

    stage: Stage
    static: StaticKey
    units: list[UnitPlan]
    removed: list[str]
    skipped: str = ""
    idle: frozenset[str] = frozenset()  # unconfigured sources that leave the stage nothing to do
    fresh_units: list[str] = field(default_factory=list)
    fresh_outputs: dict[str, str] = field(default_factory=dict)  # output clip -> digest
    fresh_parents: dict[str, str] = field(default_factory=dict)  # expand stages: child clip -> unit
    fingerprint: str | None = None  # of a clip stage's whole input (see Planner.input_fingerprint)

    def by_state(self, state: str) -> list[UnitPlan]:
        return [u for u in self.units if u.state == state]


class Planner:
    """Plans stages against one manifest and blob listing."""

    def __init__(self, manifest: Manifest, store: BlobStore, sources: set[str], clip_glob: str | None = None,
                 retry_quarantined: bool = False):
        self.manifest = manifest
        self.store = store
        self.cas_signature = store.signature()
        self._blobs: set[str] | None = None
        self.verified_states: set[str] = set()  # stage states whose blobs this planner saw listed
        self.sources = sources
        self._quoted: dict[str, str] = {}  # clip id -> its JSON string, shared by all stages
        self.clip_glob = clip_glob
        self.retry_quarantined = retry_quarantined

    @property
    def blobs(self) -> set[str]:
        """Every stored digest, listed on first use (a no-op plan of clean stages never lists)."""
        if self._blobs is None:
            self._blobs = self.store.digest_set()
        return self._blobs

    def _selected(self, unit: str, root: str | None = None) -> bool:
        """Whether ``--clips`` selects a unit: its own id or the source clip it descends from."""
        if self.clip_glob is None:
            return True
        return fnmatch.fnmatchcase(unit, self.clip_glob) or (root is not None and fnmatch.fnmatchcase(root, self.clip_glob))

    # -- units and their inputs ---------------------------------------------------------
    def _fresh_pass(self, stage: Stage, static: StaticKey, avail: dict[str, Availability],
                    stage_plan: StagePlan, head_keys: dict[str, str],
                    outputs: dict[str, list[tuple[str, str]]] | dict[str, str]) -> list[str]:
        """Record every up-to-date unit of a clip stage in ``stage_plan``; return the other clips.

        This is the no-op path of a large dataset: one string, one sha256 and a few dict lookups
        per unit. Everything unusual (missing or blocked inputs, optional ports, a changed key,
        a missing blob) is left to the detailed pass.
        """
        prim = primary_availability(stage, avail)
        primary_clips = prim.files if prim.is_source else prim.digests
        tables: list[tuple[str, Any]] = []
        for port in sorted(stage.inputs):
            inp = stage.inputs[port]
            up = avail[inp.ref]
            if inp.broadcast:
                digest = up.digests.get(GLOBAL_UNIT)
                if digest is None:
                    return sorted(set(primary_clips) | set(prim.unavailable))
                tables.append((quote(port), digest))
            else:
                tables.append((quote(port), up.digest_map()))
        slow = list(prim.unavailable)
        blocked = set().union(*(avail[i.ref].unavailable for i in stage.inputs.values() if not i.broadcast))
        quoted, blobs = self._quoted, self.blobs
        fresh_units, fresh_outputs = stage_plan.fresh_units, stage_plan.fresh_outputs
        selected = self._selected if self.clip_glob is not None else None
        for clip in primary_clips:
            if selected is not None and not selected(clip, prim.root(clip)):
                continue
            head_key = head_keys.get(clip)
            if head_key is None or clip in blocked:
                slow.append(clip)
                continue
            parts = []
            for qport, table in tables:
                digest = table if isinstance(table, str) else table.get(clip)
                if digest is None:
                    break
                parts.append(f'{qport}:"{digest}"')
            else:
                q = quoted.get(clip)
                if q is None:
                    q = quoted[clip] = quote(clip)
                key = key_from_parts(static.digest, q, parts)
                if key == head_key:
                    out = outputs.get(clip)
                    if stage.expand:
                        if out and all(d in blobs for _, d in out):
                            fresh_units.append(clip)
                            for child, d in out:
                                fresh_outputs[child] = d
                                stage_plan.fresh_parents[child] = clip
                            continue
                    elif out in blobs:
                        fresh_units.append(clip)
                        fresh_outputs[clip] = out
                        continue
            slow.append(clip)
        return sorted(slow)

    def _clip_units(self, stage: Stage, avail: dict[str, Availability], clips: list[str]
                    ) -> tuple[list[UnitPlan], dict[str, dict[str, str | None]]]:
        """Detailed units (inputs, lineage, digests) of the given clips of a clip stage."""
        primary = stage.primary_port()
        assert primary is not None
        prim = primary_availability(stage, avail)
        units: list[UnitPlan] = []
        digests: dict[str, dict[str, str | None]] = {}
        broadcast: dict[str, tuple[str | None, str]] = {}
        for port, inp in stage.inputs.items():
            if inp.broadcast:
                up = avail[inp.ref]
                broadcast[port] = (up.digests.get(GLOBAL_UNIT), up.unavailable.get(GLOBAL_UNIT, "not built"))
        for clip in clips:
            if not self._selected(clip, prim.root(clip)):
                continue
            if clip in prim.unavailable:
                units.append(UnitPlan(clip, "blocked", f"input {primary!r} from {stage.inputs[primary].ref}: "
                                                       f"{prim.unavailable[clip]}"))
                continue
            plan = UnitPlan(clip, "")
            port_digests: dict[str, str | None] = {}
            for port, inp in stage.inputs.items():
                up = avail[inp.ref]
                if inp.broadcast:
                    digest, why = broadcast[port]
                    if digest is None:
                        plan.state, plan.reason = "blocked", f"broadcast input {port!r} from {inp.ref}: {why}"
                        break
                    plan.inputs[port] = ("blob", digest)
                    plan.lineage.append((port, GLOBAL_UNIT, inp.ref, digest))
                    port_digests[port] = digest
                    continue
                if clip in up.unavailable:
                    plan.state, plan.reason = "blocked", f"input {port!r} from {inp.ref}: {up.unavailable[clip]}"
                    break
                present = clip in (up.files if up.is_source else up.digests)
                if not present:
                    if inp.optional:
                        plan.inputs[port] = ("none",)
                        plan.lineage.append((port, clip, inp.ref, None))
                        port_digests[port] = None
                        continue
                    plan.state = "missing"
                    plan.reason = f"missing input: {inp.ref} has no clip {clip!r} (port {port!r})"
                    port_digests[port] = None
                    plan.lineage.append((port, clip, inp.ref, None))
                    continue
                ref = up.ref(clip)
                plan.inputs[port] = ref
                plan.lineage.append((port, clip, inp.ref, ref[-1]))
                port_digests[port] = ref[-1]
            units.append(plan)
            digests[clip] = port_digests
        return units, digests

    def _group(self, stage: Stage, params: Any, prim: Availability, clips: list[str]) -> Mapping[str, list[str]]:
        """``group_by(clips, params)``, or ``group_by(clips, params, sizes)`` when it takes the stored
        byte size of each clip's input (sources: the file size from the scan's listing, local or
        remote, never a read of the file; a clip not built yet: 0)."""
        assert stage.group_by is not None
        if "sizes" not in inspect.signature(stage.group_by).parameters:
            return stage.group_by(clips, params)
        if prim.is_source:
            sizes = {c: prim.files[c].size if prim.files[c].size >= 0 else os.path.getsize(prim.files[c].path)
                     for c in clips}
        else:
            known = self.manifest.artifact_sizes([prim.digests[c] for c in clips])
            sizes = {c: known.get(prim.digests[c], 0) for c in clips}
        return stage.group_by(clips, params, sizes=sizes)

    def _set_units(self, stage: Stage, params: Any, avail: dict[str, Availability]) -> tuple[list[UnitPlan], dict[str, dict[str, str | None]]]:
        """Units of global and group stages: each sees a set of clips per port."""
        primary = next(iter(stage.inputs))
        prim = avail[stage.inputs[primary].ref]
        clips = sorted(prim.files if prim.is_source else prim.digests)
        if stage.granularity == "global":
            groups = {GLOBAL_UNIT: clips}
        else:
            assert stage.group_by is not None
            groups = {str(g): sorted(m) for g, m in self._group(stage, params, prim, clips).items()}
            known = set(clips)
            for g, members in groups.items():
                stray = [m for m in members if m not in known]
                if stray:
                    raise DagError(f"group_by of stage {stage.name!r} put unknown clip {stray[0]!r} in group {g!r}")
        units: list[UnitPlan] = []
        digests: dict[str, dict[str, str | None]] = {}
        for group, members in sorted(groups.items()):
            plan = UnitPlan(group, "")
            port_digests: dict[str, str | None] = {}
            for port, inp in stage.inputs.items():
                up = avail[inp.ref]
                if not up.is_source and GLOBAL_UNIT in up.digests:  # a global upstream: its one output
                    have = [GLOBAL_UNIT]
                elif not up.is_source and GLOBAL_UNIT in up.unavailable:  # ... that failed or is blocked
                    plan.state, plan.reason = "blocked", f"input {port!r} from {inp.ref}: {up.unavailable[GLOBAL_UNIT]}"
                    break
                else:
                    have = [c for c in members if c in (up.files if up.is_source else up.digests)]
                    if not have and stage.granularity == "global" and not up.supplementary and not up.incomplete:
                        plan.state, plan.error_type = "missing", "EmptyInput"
                        plan.reason = f"input {port!r} from {inp.ref} is empty: {up.empty_reason or 'no clips'}"
                refs = [(c, up.ref(c)) for c in have]
                plan.inputs[port] = ("clips", refs)
                plan.lineage.extend((port, c, inp.ref, r[-1]) for c, r in refs)
                port_digests[port] = merkle_root((c, r[-1]) for c, r in refs)
                if up.incomplete:
                    port_digests[port] = PENDING + "incomplete"
            units.append(plan)
            digests[group] = port_digests
        return units, digests

    # -- classification ------------------------------------------------------------------
    def input_fingerprint(self, stage: Stage, static: StaticKey,
                          avail: dict[str, Availability]) -> tuple[str, list[str]] | None:
        """One digest of everything that enters the keys of a clip stage (static digest, clip ids,
        every port's digests), with the sorted clip ids; None when some input is missing,
        blocked or pending. Equal to the fingerprint recorded after a clean run of the stage,
        it proves every unit fresh without computing a single key."""
        prim = primary_availability(stage, avail)
        if prim.unavailable or prim.incomplete:
            return None
        clips = sorted(prim.files if prim.is_source else prim.digests)
        h = hashlib.sha256(static.digest.encode())
        h.update(SEPARATOR.join(clips).encode())
        for port in sorted(stage.inputs):
            inp = stage.inputs[port]
            up = avail[inp.ref]
            if inp.broadcast:
                digest = up.digests.get(GLOBAL_UNIT)
                if digest is None or digest.startswith(PENDING):
                    return None
                h.update(f"\x1e{port}\x1e{digest}".encode())
                continue
            if up.unavailable:
                return None
            table = up.digest_map()
            try:
                values = SEPARATOR.join([table[c] for c in clips])
            except KeyError:
                return None
            if PENDING in values:
                return None
            h.update(f"\x1e{port}\x1e{values}".encode())
        return h.hexdigest(), clips

    def _recorded_state(self, stage: Stage, static: StaticKey, avail: dict[str, Availability],
                        plan: StagePlan) -> bool:
        """Mark every unit fresh at once when the stage's input fingerprint and static digest equal
        those recorded after its last clean run and all its blobs exist."""
        found = self.input_fingerprint(stage, static, avail)
        if found is None:
            return False
        plan.fingerprint, clips = found
        state = self.manifest.stage_state(stage.name)
        if state is None or state[0] != static.digest or state[1] != plan.fingerprint:
            return False
        _, _, out_clips, out_digests, out_units, cas = state
        if cas != self.cas_signature:  # blobs were added or removed since: check them
            if not self.blobs.issuperset(out_digests):
                return False
            self.verified_states.add(stage.name)
        plan.fresh_units = clips
        plan.fresh_outputs = dict(zip(out_clips, out_digests))
        if stage.expand:
            plan.fresh_parents = dict(zip(out_clips, out_units))
        return True

    def plan_stage(self, stage: Stage, static: StaticKey, params: Any, avail: dict[str, Availability]) -> StagePlan:
        plan = StagePlan(stage, static, [], [])
        plan.idle = idle_sources(stage, avail)
        if plan.idle:  # nothing to do: what an earlier run built from those sources is dropped
            held = set(self.manifest.head_keys(stage.name)) | set(self.manifest.quarantined(stage.name))
            plan.removed = sorted(u for u in held if self._selected(u))
            return plan
        if stage.granularity != "clip" and self.clip_glob is not None:
            plan.skipped = f"{stage.granularity} stage skipped with --clips"
            return plan
        if stage.granularity == "clip" and self.clip_glob is None and self._recorded_state(stage, static, avail, plan):
            return plan
        single = stage.granularity == "clip" and not stage.expand
        outputs_single = self.manifest.outputs(stage.name) if single else {}
        outputs = self.manifest.outputs_by_unit(stage.name) if not single else {}
        head_keys = self.manifest.head_keys(stage.name)
        heads = {u: Head(k, "ok") for u, k in head_keys.items()} if stage.granularity != "clip" else {}
        for u, k in self.manifest.quarantined(stage.name).items():
            heads[u] = Head(k, "quarantined")
        if stage.granularity == "clip":
            slow = self._fresh_pass(stage, static, avail, plan, head_keys, outputs_single if single else outputs)
            for u in slow:
                if u not in heads and u in head_keys:
                    heads[u] = Head(head_keys[u], "ok")
            units, digests = self._clip_units(stage, avail, slow)
        else:
            units, digests = self._set_units(stage, params, avail)
        keyed = [u for u in units if u.state in ("", "missing")]
        for u in keyed:
            u.key = unit_key(static.digest, u.unit, digests[u.unit])
        unknown = [u.key for u in keyed if u.state == "" and (heads.get(u.unit) is None or heads[u.unit].key != u.key)]
        known = self.manifest.known_actions(unknown) if unknown else set()
        for u in units:
            head = heads.get(u.unit)
            if single:
                u.previous_outputs = [(u.unit, outputs_single[u.unit])] if u.unit in outputs_single else []
            else:
                u.previous_outputs = outputs.get(u.unit, [])
            if u.state == "missing":
                if head is not None and head.key == u.key and head.status == "quarantined" and not self.retry_quarantined:
                    u.state, u.reason = "quarantined", f"quarantined earlier: {u.reason}"
                continue
            if u.state == "blocked":
                continue
            self._classify(stage, static, u, head, digests[u.unit], known)
        present = {u.unit for u in units}
        present.update(plan.fresh_units)
        prim_roots = primary_availability(stage, avail).roots
        plan.removed = sorted(unit for unit in set(head_keys) | set(heads)
                              if unit not in present and self._selected(unit, prim_roots.get(unit)))
        plan.units = units
        return plan

    def _classify(self, stage: Stage, static: StaticKey, u: UnitPlan, head: Head | None,
                  port_digests: dict[str, str | None], known: set[str]) -> None:
        if head is not None and head.key == u.key:
            if head.status == "quarantined":
                if self.retry_quarantined:
                    u.state, u.reason = "stale", "retrying quarantined clip (--retry-quarantined)"
                else:
                    u.state, u.reason = "quarantined", "quarantined earlier with the same key"
                return
            # an expand unit may rightly have produced no child (e.g. a file it skips)
            if all(d in self.blobs for _, d in u.previous_outputs) and (u.previous_outputs or stage.expand):
                u.state = "fresh"
            else:
                u.state, u.reason = "stale", "output missing"
            return
        reason = self.reason(stage, static, u, head, port_digests)
        if u.key in known:
            cached = self.manifest.action_outputs(u.key)
            if (cached or stage.expand) and all(d in self.blobs for _, d in cached):
                u.state, u.reason, u.cached_outputs = "cached", reason, cached
                return
        u.state, u.reason = "stale", reason

    # -- reasons -----------------------------------------------------------------------
    def reason(self, stage: Stage, static: StaticKey, u: UnitPlan, head: Head | None,
               port_digests: dict[str, str | None]) -> str:
        if head is None:
            return "new clip" if stage.granularity == "clip" else f"new {'group' if stage.granularity == 'group' else 'output'}"
        old = self._old_ingredients(stage, head)
        if old is None:
            return "key changed (no record of the previous action)"
        ingredients, old_ports = old
        reasons: list[str] = []
        if ingredients["stage_version"] != static.version:
            reasons.append(f"version of stage {stage.name} changed ({ingredients['stage_version']} -> {static.version})")
        if ingredients["code_digest"] != static.code.digest:
            before = self.manifest.document(ingredients["code_digest"]) or {}
            files = changed_files(before, static.code.files)
            shown = ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
            reasons.append(f"code of {shown or 'the stage'} changed")
        if ingredients["params_digest"] != static.params_digest:
            before = self.manifest.document(ingredients["params_digest"]) or {}
            keys = sorted(k for k in set(before) | set(static.params) if before.get(k) != static.params.get(k))
            reasons.extend(f"params.{stage.name}.{k} changed" for k in keys)
        if ingredients["env_digest"] != static.env_digest:
            reasons.append(self._env_reason(ingredients["env_digest"], static.env))
        if (ingredients["schema"], ingredients["schema_version"]) != (static.schema, static.schema_version):
            reasons.append(f"schema changed ({ingredients['schema']} v{ingredients['schema_version']} -> "
                           f"{static.schema} v{static.schema_version})")
        for port, inp in stage.inputs.items():
            before = old_ports.get(port, {})
            if stage.granularity == "clip":
                old_digest = next(iter(before.values()), None)
                if old_digest != port_digests.get(port):
                    reasons.append(self._input_reason(stage, port, u.unit))
            else:
                now = {c: d for p, c, _, d in u.lineage if p == port}
                added = len(set(now) - set(before))
                dropped = len(set(before) - set(now))
                changed = sum(1 for c in set(now) & set(before) if now[c] != before[c])
                if added or dropped or changed or (port_digests.get(port) or "").startswith(PENDING):
                    detail = ", ".join(f"{n} {w}" for n, w in ((changed, "changed"), (added, "added"),
                                                               (dropped, "removed")) if n)
                    kind = "source" if inp.ref in self.sources else "stage"
                    reasons.append(f"input from {kind} {inp.ref} changed" + (f" ({detail})" if detail else " (pending)"))
        return "; ".join(reasons) or "key changed"

    def _input_reason(self, stage: Stage, port: str, unit: str) -> str:
        ref = stage.inputs[port].ref
        if ref in self.sources:
            return "source changed"
        return f"input from stage {ref} changed"

    def _old_ingredients(self, stage: Stage, head: Head) -> tuple[dict[str, Any], dict[str, dict[str, str | None]]] | None:
        if head.status == "quarantined":
            record = self.manifest.quarantine_record(stage.name, head.key)
            if record is None:
                return None
            return record["ingredients"], record["ports"]
        action = self.manifest.action(head.key)
        if action is None:
            return None
        ports: dict[str, dict[str, str | None]] = {}
        for port, clip, digest in self.manifest.action_inputs(head.key):
            ports.setdefault(port, {})[clip] = digest
        return action, ports

    def _env_reason(self, old_digest: str, env: dict[str, Any]) -> str:
        before = self.manifest.document(old_digest)
        if not before:
            return "environment changed"
        diffs = []
        if before.get("python") != env.get("python"):
            diffs.append(f"python {before.get('python')} -> {env.get('python')}")
        old_libs, new_libs = before.get("libraries", {}), env.get("libraries", {})
        for lib in sorted(set(old_libs) | set(new_libs)):
            if old_libs.get(lib) != new_libs.get(lib):
                diffs.append(f"{lib} {old_libs.get(lib)} -> {new_libs.get(lib)}")
        return "environment changed" + (f" ({', '.join(diffs)})" if diffs else "")
