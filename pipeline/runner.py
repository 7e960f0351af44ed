"""``motionpipe run``: plan each stage, send its stale units to the executor in batches,
record every result in the manifest as it arrives.

Crash safety: a worker writes blobs atomically before it reports them; the coordinator
commits a batch's results in one SQLite transaction, and a unit's head only ever points at
blobs that exist. A killed run leaves at most some unreferenced blobs and temp files behind;
the next run cleans the temp files and carries on from the committed heads.
"""

from __future__ import annotations

import math
import pickle
import queue
import time
from concurrent.futures import Executor, Future
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from . import faults
from .dag import Dag
from .errors import ConfigError, StoreError
from .executors import make_executor
from .keys import StaticKey
from .manifest import ActionRecord, Manifest
from .planner import (
    Availability,
    Planner,
    StagePlan,
    UnitPlan,
    derived_roots,
    empty_reason,
    not_configured,
    paused_gc,
)
from .progress import Reporter
from .stage import Stage
from .worker import Batch, Item, ItemResult, run_batch
from .workspace import Workspace


STOPPED = "run stopped (--fail-fast)"  # the skip note of stages a --fail-fast run never reached
INFRA_STOPPED = "run stopped (the blob store or the executor failed)"
NOTICE_LINES = 10  # notices printed per stage and run; the rest are counted (all kept, `motionpipe notices`)


@dataclass
class RunOptions:
    dag: str | None = None
    stages: list[str] = field(default_factory=list)
    clips: str | None = None
    executor: str | None = None
    workers: int | None = None
    batch_size: int | None = None
    keep_going: bool | None = None
    retry_quarantined: bool = False
    wait: bool = False
    command: str = "run"


@dataclass
class StageSummary:
    stage: str
    fresh: int = 0
    cached: int = 0
    executed: int = 0
    failed: int = 0
    blocked: int = 0
    quarantined: int = 0
    removed: int = 0
    skipped: str = ""
    note: str = ""  # "nothing to do (source x not configured)"
    seconds: float = 0.0

    def counts(self) -> dict[str, Any]:
        return {"executed": self.executed, "cached": self.cached, "up to date": self.fresh,
                "failed": self.failed, "still quarantined": self.quarantined, "blocked": self.blocked,
                "removed": self.removed, "seconds": round(self.seconds, 3)}


@dataclass
class RunSummary:
    run_id: int
    stages: list[StageSummary]
    failures: list[tuple[str, str, str]]  # (stage, unit, message)
    aborted: bool = False
    stopped_by: str = ""  # the blob store or the executor failed: the run stopped, nothing was quarantined for it

    @property
    def executed(self) -> int:
        return sum(s.executed for s in self.stages)

    @property
    def ok(self) -> bool:
        return not (self.failures or self.aborted or self.stopped_by or any(s.quarantined for s in self.stages))


def _ingredients(static: StaticKey) -> dict[str, str]:
    return {"stage_version": static.version, "code_digest": static.code.digest,
            "params_digest": static.params_digest, "env_digest": static.env_digest,
            "schema": static.schema, "schema_version": static.schema_version}


class Runner:
    """Runs one DAG over one workspace; the only writer of its manifest."""

    def __init__(self, ws: Workspace, options: RunOptions, reporter: Reporter):
        self.ws = ws
        self.opt = options
        self.reporter = reporter
        cfg = ws.config
        self.kind = options.executor or cfg.executor
        self.workers = options.workers or cfg.effective_workers()
        self.batch_size = options.batch_size if options.batch_size is not None else cfg.batch_size
        self.keep_going = cfg.keep_going if options.keep_going is None else options.keep_going
        self.failures: list[tuple[str, str, str]] = []
        self.stop = False
        self.recorded: set[str] = set()  # stages whose clean state this run recorded
        self.notices_seen = 0  # notices of the stage being run (NOTICE_LINES of them are printed)
        self.stopped_by = ""  # the first infrastructure failure: stops the run without quarantining anything
        self._executor: Executor | None = None

    # -- executor lifecycle ---------------------------------------------------------------
    def executor(self) -> Executor:
        if self._executor is None:
            cfg = self.ws.config
            try:
                self._executor = make_executor(self.kind, self.workers, address=cfg.address, processes=cfg.processes,
                                               python_path=self.ws.import_paths(), env_libraries=cfg.env_libraries)
            except ConfigError as exc:
                if str(exc).startswith("executor."):  # a key of this toml (executor.address): name the file
                    raise ConfigError(f"{cfg.path.name}: {exc}") from None
                raise
        return self._executor

    def _check_process_local(self) -> None:
        """``memory://`` stores and sources live in one process: only serial runs and Dask threads
        (``executor.processes = false``, no address) can use them."""
        cfg = self.ws.config
        if self.kind == "serial" or (self.kind == "dask" and not cfg.processes and not cfg.address):
            return
        places = [("store.blobs", cfg.blobs), *((f"sources.{n}.path", str(p)) for n, p in sorted(cfg.sources.items()))]
        for where, location in places:
            if location.startswith("memory://"):
                raise ConfigError(f"{cfg.path.name}: {where} = {location!r} is process-local; workers of the "
                                  f"{self.kind} executor cannot see it (use the serial executor, or dask with "
                                  f"executor.processes = false)")

    def _reset_executor(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    # -- main loop ----------------------------------------------------------------------------
    def run(self, dag: Dag, manifest: Manifest) -> RunSummary:
        params = self.ws.bind_params(dag, self.opt.dag)
        statics = self.ws.static_keys(dag, params)
        self._check_process_local()
        try:
            self.ws.blobs.ensure()
            self.ws.blobs.clear_tmp()
        except Exception as exc:  # noqa: BLE001 - any backend error: one line naming the store
            raise StoreError(f"blob store {self.ws.blobs.location}: {type(exc).__name__}: {exc}") from None
        if self.kind == "dask" and self.ws.config.address:  # size batches for the cluster's workers
            self.workers = getattr(self.executor(), "workers", self.workers)
        run_id = manifest.start_run(self.opt.command, dag.name, self.kind, self.workers)
        self.run_id = run_id
        self.manifest = manifest
        summaries: list[StageSummary] = []
        try:
            with manifest:
                for st in dag.stages:
                    s = statics[st.name]
                    manifest.put_document(s.code.digest, "code", s.code.files)
                    manifest.put_document(s.params_digest, "params", s.params)
                    manifest.put_document(s.env_digest, "env", s.env)
            scans = self.ws.scan(dag, manifest)
            for name, scan in scans.items():
                if scan.memo_updates or scan.memo_removed:
                    manifest.update_source_memo(name, scan.memo_updates, scan.memo_removed)
            faults.checkpoint("after_scan")
            avail = self.ws.source_availability(dag, scans)
            planner = Planner(manifest, self.ws.blobs, set(dag.sources), self.opt.clips, self.opt.retry_quarantined)
            selected = dag.upstream(self.opt.stages) if self.opt.stages else dag.stages
            for st in selected:
                if self.stop:
                    summaries.append(StageSummary(st.name, skipped=INFRA_STOPPED if self.stopped_by else STOPPED))
                    continue
                t0 = time.perf_counter()
                with paused_gc():
                    plan = planner.plan_stage(st, statics[st.name], params[st.name], avail)
                summary = self._run_stage(plan, params[st.name], t0)
                avail[st.name] = self._availability(plan, manifest, avail)
                summaries.append(summary)
            self._record_stages(run_id, summaries)
            if not self.stopped_by:  # an unreachable store cannot be listed; nothing is confirmed then
                manifest.confirm_stage_states(self.ws.blobs.signature(), planner.cas_signature,
                                              planner.verified_states | self.recorded)
        except BaseException:
            self._record_stages(run_id, summaries)
            manifest.finish_run(run_id, "error", sum(s.executed for s in summaries),
                                sum(s.cached for s in summaries), len(self.failures))
            raise
        finally:
            self._reset_executor()
        result = RunSummary(run_id, summaries, self.failures, aborted=self.stop and not self.stopped_by,
                            stopped_by=self.stopped_by)
        # What this workspace references, for gc of a blob store other workspaces share (a no-op
        # run changed nothing the last published refs do not hold; gc publishes them too).
        if not self.stopped_by and any(s.executed or s.cached or s.removed or s.blocked for s in summaries):
            self.ws.blobs.write_refs(self.manifest.workspace_id(), self.manifest.referenced_digests())
        status = "ok" if result.ok else ("aborted" if self.stop else "failed")
        manifest.finish_run(run_id, status, result.executed, sum(s.cached for s in summaries),
                            sum(s.failed for s in summaries))
        return result

    def _record_stages(self, run_id: int, summaries: list[StageSummary]) -> None:
        """Every stage's counts and note of this run, in one transaction (not one per stage)."""
        self.manifest.record_stages(run_id, [(s.stage, s.executed, s.cached, s.fresh, s.failed, s.seconds, s.note)
                                             for s in summaries if s.skipped not in (STOPPED, INFRA_STOPPED)])

    def _availability(self, plan: StagePlan, manifest: Manifest,
                      upstream: dict[str, Availability]) -> Availability:
        """What an executed stage offers downstream: its committed outputs, and why others are missing."""
        st = plan.stage
        if plan.idle:
            return Availability.idle(plan.idle)
        out = Availability(digests=manifest.outputs(st.name))
        children = dict(manifest.output_units(st.name)) if st.expand else {}
        out.roots = derived_roots(st, upstream, children)
        failed = {unit for stage, unit, _ in self.failures if stage == st.name}
        lost: dict[str, str] = {}  # units that produced nothing because they failed or were blocked
        for u in plan.units:
            if u.unit in out.digests or (st.expand and any(c in out.digests for c, _ in u.previous_outputs)):
                continue
            if u.state in ("blocked", "quarantined", "missing", "stale"):
                why = "quarantined" if u.state != "blocked" else f"blocked ({u.reason})"
                if u.state != "stale" or u.unit in failed:
                    lost[u.unit] = why
                for clip in ([c for c, _ in u.previous_outputs] if st.expand else [u.unit]):
                    out.unavailable[clip] = why
        if not out.digests:
            out.empty_reason = empty_reason(st, len(plan.units) + len(plan.fresh_units), lost, upstream)
        return out

    # -- one stage ---------------------------------------------------------------------------
    def _run_stage(self, plan: StagePlan, params: Any, t0: float) -> StageSummary:
        st = plan.stage
        summary = StageSummary(st.name, skipped=plan.skipped)
        manifest = self.manifest
        if plan.idle:
            summary.note = not_configured(plan.idle)
            with manifest:
                for unit in plan.removed:
                    manifest.drop_unit(st.name, unit)
            summary.removed = len(plan.removed)
            self.reporter.stage_idle(st.name, summary.note)
            summary.seconds = time.perf_counter() - t0
            return summary
        stale = plan.by_state("stale")
        self.notices_seen = 0
        up_to_date = len(plan.fresh_units) + len(plan.by_state("fresh")) + len(plan.by_state("cached"))
        self.reporter.stage_start(st.name, len(stale), up_to_date)
        summary.fresh = len(plan.fresh_units)
        with manifest:
            for unit in plan.removed:
                manifest.drop_unit(st.name, unit)
            summary.removed = len(plan.removed)
            for u in plan.units:
                if u.state == "fresh":
                    summary.fresh += 1
                elif u.state == "cached":
                    manifest.set_head(st.name, u.unit, u.key, u.cached_outputs, self.run_id)
                    summary.cached += 1
                elif u.state == "quarantined":
                    summary.quarantined += 1
                elif u.state == "blocked":
                    manifest.drop_unit(st.name, u.unit)
                    summary.blocked += 1
                elif u.state == "missing":
                    self._fail(plan, u, u.error_type, u.reason, "")
                    summary.failed += 1
        if stale:
            self._execute(plan, stale, params, summary)
        clean = not (summary.failed or summary.quarantined or summary.blocked or self.stop)
        if clean and plan.fingerprint is not None and self.opt.clips is None:
            outputs = manifest.outputs(st.name)
            parents = dict(manifest.output_units(st.name)) if st.expand else None
            manifest.put_stage_state(st.name, plan.static.digest, plan.fingerprint, outputs, parents)
            self.recorded.add(st.name)
        summary.seconds = time.perf_counter() - t0
        if self.notices_seen > NOTICE_LINES:
            self.reporter.message(f"notice: {st.name}: {self.notices_seen - NOTICE_LINES} more notices not shown "
                                  f"(motionpipe notices --stage {st.name})")
        self.reporter.stage_end(st.name, summary.counts())
        return summary

    def _stop_for(self, detail: str, what: str) -> None:
        """Stop the run for a failure of the infrastructure (the blob store, the executor): nothing
        is quarantined for it, so the next run does the rest without --retry-quarantined."""
        if not self.stopped_by:
            self.stopped_by = f"{what}: {detail}"
            self.reporter.message(f"error: {what} ({detail}); stopping, nothing is quarantined for it: "
                                  f"run again when it is back")
        self.stop = True

    def _fail(self, plan: StagePlan, u: UnitPlan, error_type: str, message: str, tb: str) -> None:
        ports: dict[str, dict[str, str | None]] = {}
        for port, clip, _, digest in u.lineage:
            ports.setdefault(port, {})[clip] = digest
        self.manifest.commit_failure(plan.stage.name, u.unit, u.key, self.run_id, error_type, message, tb,
                                     {"ingredients": _ingredients(plan.static), "ports": ports})
        self.failures.append((plan.stage.name, u.unit, f"{error_type}: {message}"))
        if not self.keep_going:
            self.stop = True

    def _batch_size(self, n: int) -> int:
        if self.batch_size:
            return self.batch_size
        return max(1, min(64, math.ceil(n / (self.workers * 4))))

    def _execute(self, plan: StagePlan, stale: list[UnitPlan], params: Any, summary: StageSummary) -> None:
        st: Stage = plan.stage
        by_unit = {u.unit: u for u in stale}
        size = self._batch_size(len(stale))
        # (units, isolated): an isolated batch runs alone, to tell which clip kills a worker.
        pending: list[tuple[list[UnitPlan], bool]] = [(stale[i:i + size], False)
                                                      for i in range(0, len(stale), size)]
        pending.reverse()  # pop() from the end keeps clip order
        done: "queue.Queue[tuple[Future, list[UnitPlan], bool]]" = queue.Queue()
        in_flight = 0
        window = 1 if self.kind == "serial" else self.workers * (4 if self.kind == "dask" else 2)

        python_path = self.ws.import_paths()
        stage_ref = pickle.dumps(st)  # once per stage, not per batch

        def submit(units: list[UnitPlan], isolated: bool) -> None:
            batch = Batch(stage=stage_ref, params=params,
                          store=self.ws.blobs.location, python_path=python_path,
                          items=[Item(u.unit, u.key, u.inputs) for u in units])
            try:
                future = self.executor().submit(run_batch, batch)
            except BrokenProcessPool as exc:  # the pool broke before its failed batch came back
                future = Future()
                future.set_exception(exc)
            future.add_done_callback(lambda f: done.put((f, units, isolated)))

        while pending or in_flight:
            while pending and not self.stop and in_flight < window:
                units, isolated = pending[-1]
                if isolated and in_flight:
                    break
                pending.pop()
                submit(units, isolated)
                in_flight += 1
                if isolated:
                    break
            if in_flight == 0:
                break
            future, units, isolated = done.get()
            in_flight -= 1
            error = future.exception()
            if error is None:
                self._commit(plan, future.result(), by_unit, summary)
                continue
            lost = getattr(self._executor, "lost", lambda: "")() if self._executor is not None else ""
            if lost:  # the executor itself is gone (a Dask scheduler killed): not the clips' fault
                self._stop_for(f"{st.name}: {lost}", "the Dask scheduler is lost")
                continue
            # The worker died (or the executor failed): which clip caused it is unknown, so each
            # clip of the batch is retried alone; one that fails alone is quarantined.
            if isinstance(error, BrokenProcessPool):
                self._reset_executor()
            if isolated and len(units) == 1:
                with self.manifest:
                    self._fail(plan, units[0], "WorkerLost", "worker died while processing this clip: "
                                                             f"{type(error).__name__}: {error}", "")
                summary.failed += 1
                self.reporter.advance(st.name, 1)
            else:
                pending.extend(([u], True) for u in reversed(units))

    def _commit(self, plan: StagePlan, results: list[ItemResult], by_unit: dict[str, UnitPlan],
                summary: StageSummary) -> None:
        """Record one finished batch in one transaction."""
        st, static = plan.stage, plan.static
        faults.checkpoint("before_commit")
        with self.manifest:
            records: list[ActionRecord] = []
            claimed: dict[str, str] = {}  # children produced earlier in this batch
            notices = [(res.unit, text) for res in results for text in res.notices]
            if notices:
                self.manifest.record_notices(self.run_id, st.name, notices)
                for unit, text in notices[:max(0, NOTICE_LINES - self.notices_seen)]:
                    self.reporter.message(f"notice: {st.name} {unit}: {text}")
                self.notices_seen += len(notices)
            for res in results:
                u = by_unit[res.unit]
                clash = None
                if st.expand and res.ok:
                    children = [c for c, *_ in res.outputs]
                    clash = next(((c, claimed[c]) for c in children if c in claimed), None) \
                        or self.manifest.clip_owner(st.name, children, res.unit)
                    if not clash:
                        claimed.update((c, res.unit) for c in children)
                if clash:
                    self._fail(plan, u, "DuplicateClip", f"child clip {clash[0]!r} is already produced by "
                                                         f"unit {clash[1]!r} of stage {st.name}", "")
                    summary.failed += 1
                elif res.ok:
                    records.append(ActionRecord(
                        key=res.key, stage=st.name, unit=res.unit, stage_version=static.version,
                        code_digest=static.code.digest, params_digest=static.params_digest,
                        env_digest=static.env_digest, schema=static.schema, schema_version=static.schema_version,
                        seconds=res.seconds, inputs=u.lineage, outputs=res.outputs))
                elif res.store_error:  # the clip stays stale: the next run does it, no --retry-quarantined
                    self._stop_for(f"{st.name} {res.unit}: {res.message}", "blob store failed")
                else:
                    self._fail(plan, u, res.error_type, res.message, res.traceback)
                    summary.failed += 1
            for rec in self.manifest.commit_successes(records, self.run_id):
                self.reporter.message(f"warning: stage {st.name} is not deterministic: {rec.unit} "
                                      f"gave different bytes for the same key {rec.key[:12]}")
            summary.executed += len(records)
        faults.checkpoint("after_commit")
        self.reporter.advance(st.name, len(results))


def run_workspace(ws: Workspace, options: RunOptions, reporter: Reporter) -> RunSummary:
    """Take the store lock, run the DAG, release the lock."""
    from .lock import StoreLock

    dag = ws.load_dag(options.dag)
    lock = StoreLock(ws.store)
    lock.acquire(options.command, wait=options.wait)
    try:
        manifest = ws.manifest()
        try:
            return Runner(ws, options, reporter).run(dag, manifest)
        finally:
            manifest.close()
    finally:
        lock.release()
