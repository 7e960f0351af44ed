"""The SQLite manifest: runs, actions, lineage, artifacts, heads, outputs, quarantine.

One file, WAL mode. Only the coordinator writes (one transaction per finished batch);
``plan``, ``status`` and ``explain`` read while a run is going on.

Tables
  runs(run_id, started_utc, finished_utc, status, command, dag, executor, workers, ...)
  run_stages(run_id, stage, executed, cached, failed, seconds)
  actions(key, stage, unit, stage_version, code_digest, params_digest, env_digest,
          schema, schema_version, run_id, seconds)          -- one row per executed key
  action_outputs(key, clip, digest)                         -- what a key produced
  action_inputs(key, port, clip, ref, digest)               -- lineage edges (ref: source/stage)
  artifacts(digest, nbytes, codec)
  heads(stage, unit, key, status, run_id)                   -- current action per unit
  outputs(stage, clip, digest, unit)                        -- current good outputs
  quarantine(stage, unit, key, run_id, error_type, message, traceback, inputs)
  documents(digest, kind, body)                             -- code maps, params, env JSON
  source_files(source, rel, size, mtime_ns, inode, digest)  -- content-hash memo
  stage_state(stage, static, inputs, clips, digests, parents, cas) -- no-op shortcut of clip stages
  stage_notes(stage, note, run_id)                          -- e.g. "nothing to do (source x not configured)"
"""

from __future__ import annotations

import datetime as _dt
import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, NamedTuple

from .errors import MotionpipeError

SCHEMA_VERSION = "2"
SEPARATOR = "\x1f"  # joins clip ids in packed reads and stage_state

_DDL = """
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs(
  run_id INTEGER PRIMARY KEY, started_utc TEXT NOT NULL, finished_utc TEXT, status TEXT NOT NULL,
  command TEXT NOT NULL, dag TEXT NOT NULL, executor TEXT NOT NULL, workers INTEGER NOT NULL,
  executed INTEGER DEFAULT 0, cached INTEGER DEFAULT 0, failed INTEGER DEFAULT 0);
CREATE TABLE IF NOT EXISTS run_stages(
  run_id INTEGER NOT NULL, stage TEXT NOT NULL, executed INTEGER NOT NULL, cached INTEGER NOT NULL,
  fresh INTEGER NOT NULL, failed INTEGER NOT NULL, seconds REAL NOT NULL, PRIMARY KEY(run_id, stage));
CREATE TABLE IF NOT EXISTS actions(
  key TEXT PRIMARY KEY, stage TEXT NOT NULL, unit TEXT NOT NULL, stage_version TEXT NOT NULL,
  code_digest TEXT NOT NULL, params_digest TEXT NOT NULL, env_digest TEXT NOT NULL,
  schema TEXT NOT NULL, schema_version TEXT NOT NULL, run_id INTEGER NOT NULL, seconds REAL NOT NULL);
CREATE TABLE IF NOT EXISTS action_outputs(
  key TEXT NOT NULL, clip TEXT NOT NULL, digest TEXT NOT NULL, PRIMARY KEY(key, clip));
CREATE INDEX IF NOT EXISTS action_outputs_digest ON action_outputs(digest);
CREATE TABLE IF NOT EXISTS action_inputs(
  key TEXT NOT NULL, port TEXT NOT NULL, clip TEXT NOT NULL, ref TEXT NOT NULL, digest TEXT,
  PRIMARY KEY(key, port, clip));
CREATE TABLE IF NOT EXISTS artifacts(digest TEXT PRIMARY KEY, nbytes INTEGER NOT NULL, codec TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS heads(
  stage TEXT NOT NULL, unit TEXT NOT NULL, key TEXT NOT NULL, status TEXT NOT NULL, run_id INTEGER NOT NULL,
  PRIMARY KEY(stage, unit));
CREATE TABLE IF NOT EXISTS outputs(
  stage TEXT NOT NULL, clip TEXT NOT NULL, digest TEXT NOT NULL, unit TEXT NOT NULL, PRIMARY KEY(stage, clip));
CREATE INDEX IF NOT EXISTS outputs_clip ON outputs(clip);
CREATE INDEX IF NOT EXISTS outputs_unit ON outputs(stage, unit);
CREATE TABLE IF NOT EXISTS quarantine(
  stage TEXT NOT NULL, unit TEXT NOT NULL, key TEXT NOT NULL, run_id INTEGER NOT NULL, error_type TEXT NOT NULL,
  message TEXT NOT NULL, traceback TEXT NOT NULL, inputs TEXT NOT NULL, PRIMARY KEY(stage, unit));
CREATE TABLE IF NOT EXISTS documents(digest TEXT PRIMARY KEY, kind TEXT NOT NULL, body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS source_files(
  source TEXT NOT NULL, rel TEXT NOT NULL, size INTEGER NOT NULL, mtime_ns INTEGER NOT NULL,
  inode INTEGER NOT NULL, digest TEXT NOT NULL, PRIMARY KEY(source, rel));
CREATE INDEX IF NOT EXISTS source_files_digest ON source_files(digest);
CREATE TABLE IF NOT EXISTS stage_notes(stage TEXT PRIMARY KEY, note TEXT NOT NULL, run_id INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS notices(run_id INTEGER NOT NULL, stage TEXT NOT NULL, unit TEXT NOT NULL, text TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS notices_run ON notices(run_id, stage);
CREATE TABLE IF NOT EXISTS stage_state(
  stage TEXT PRIMARY KEY, static TEXT NOT NULL, inputs TEXT NOT NULL, clips TEXT NOT NULL,
  digests TEXT NOT NULL, parents TEXT NOT NULL, cas TEXT NOT NULL);
"""

# Tables whose rows depend only on the inputs (two fresh builds must agree on them).
CONTENT_TABLES = ("actions", "action_outputs", "action_inputs", "artifacts", "heads", "outputs",
                  "quarantine", "documents")
RUN_METADATA_COLUMNS = ("seconds", "run_id")


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class Head(NamedTuple):
    key: str
    status: str  # "ok" | "quarantined"


@dataclass
class ActionRecord:
    """Everything the coordinator commits for one executed (stage, unit)."""

    key: str
    stage: str
    unit: str
    stage_version: str
    code_digest: str
    params_digest: str
    env_digest: str
    schema: str
    schema_version: str
    seconds: float
    inputs: list[tuple[str, str, str, str | None]]  # (port, clip, ref, digest)
    outputs: list[tuple[str, str, int, str]]  # (clip, digest, nbytes, codec)


class Manifest:
    """Thin, explicit access to the manifest database."""

    def __init__(self, path: Path | str, readonly: bool = False):
        self.path = Path(path)
        if readonly:
            uri = f"file:{self.path}?mode=ro"
            self.db = sqlite3.connect(uri, uri=True, timeout=30, isolation_level=None)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self._check_version()
            self.db.executescript(_DDL)
            self.db.execute("INSERT OR IGNORE INTO meta VALUES('schema_version', ?)", (SCHEMA_VERSION,))
        self._check_version()

    def _check_version(self) -> None:
        """Refuse a manifest written by another schema version, naming both."""
        try:
            row = self.db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.OperationalError:  # a new, empty database
            return
        if row is not None and row[0] != SCHEMA_VERSION:
            raise MotionpipeError(f"{self.path}: manifest schema version {row[0]}, this motionpipe uses "
                                  f"{SCHEMA_VERSION}; rebuild the store in a new folder")

    def close(self) -> None:
        self.db.close()

    # -- transactions -------------------------------------------------------------------
    def __enter__(self) -> "Manifest":
        self.db.execute("BEGIN IMMEDIATE")
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.db.execute("COMMIT" if exc_type is None else "ROLLBACK")

    # -- runs -----------------------------------------------------------------------------
    def start_run(self, command: str, dag: str, executor: str, workers: int) -> int:
        with self:
            self.db.execute("UPDATE runs SET status='interrupted' WHERE status='running'")
            cur = self.db.execute(
                "INSERT INTO runs(started_utc, status, command, dag, executor, workers) VALUES(?,?,?,?,?,?)",
                (utc_now(), "running", command, dag, executor, workers))
            return int(cur.lastrowid)

    def finish_run(self, run_id: int, status: str, executed: int, cached: int, failed: int) -> None:
        with self:
            self.db.execute("UPDATE runs SET finished_utc=?, status=?, executed=?, cached=?, failed=? WHERE run_id=?",
                            (utc_now(), status, executed, cached, failed, run_id))

    def record_stages(self, run_id: int, rows: list[tuple[str, int, int, int, int, float, str]]) -> None:
        """Stages' counts in a run, (stage, executed, cached, fresh, failed, seconds, note) each, in one
        transaction. A ``note`` (e.g. why it had nothing to do) stays the stage's note until a later
        run of the stage records another, or none."""
        with self:
            self.db.executemany("INSERT OR REPLACE INTO run_stages VALUES(?,?,?,?,?,?,?)",
                                [(run_id, *row[:6]) for row in rows])
            self.db.executemany("INSERT OR REPLACE INTO stage_notes VALUES(?,?,?)",
                                [(row[0], row[6], run_id) for row in rows if row[6]])
            self.db.executemany("DELETE FROM stage_notes WHERE stage=?", [(row[0],) for row in rows if not row[6]])

    def record_notices(self, run_id: int, stage: str, rows: list[tuple[str, str]]) -> None:
        """Keep the ``pipeline.notice()`` messages of a batch, (unit, text) each, with the run."""
        self.db.executemany("INSERT INTO notices VALUES(?,?,?,?)", [(run_id, stage, u, t) for u, t in rows])

    def notices(self, run_id: int | None = None, stage: str | None = None) -> tuple[int | None, list[tuple[str, str, str]]]:
        """(run id, [(stage, unit, text)]) of run ``run_id``, by default the last run that recorded a
        notice (of ``stage``, when given); in the order they were recorded."""
        where, args = ("stage=?", (stage,)) if stage else ("1", ())
        try:
            if run_id is None:
                run_id = self.db.execute(f"SELECT max(run_id) FROM notices WHERE {where}", args).fetchone()[0]
            rows = self.db.execute(f"SELECT stage, unit, text FROM notices WHERE run_id=? AND {where} ORDER BY rowid",
                                   (run_id, *args)).fetchall()
        except sqlite3.OperationalError:  # a read-only manifest written before notices were kept
            return None, []
        return run_id, rows

    def stage_notes(self) -> dict[str, str]:
        """stage -> its note from the last run that ran it (stages without one are absent)."""
        try:
            return dict(self.db.execute("SELECT stage, note FROM stage_notes ORDER BY stage"))
        except sqlite3.OperationalError:  # a read-only manifest written before notes existed
            return {}

    # -- reads used by the planner -----------------------------------------------------
    def _pairs(self, table: str, a: str, b: str, where: str, args: tuple[Any, ...]) -> dict[str, str]:
        """``{a: b}`` over matching rows, fetched as one concatenated string: one Python object per
        value instead of one row tuple, which is what keeps a no-op plan over millions of rows fast."""
        try:
            count, packed = self.db.execute(
                f"SELECT count(*), group_concat({a} || char(31) || {b}, char(31)) FROM {table} WHERE {where}",
                args).fetchone()
        except sqlite3.DataError:  # longer than SQLite's string limit: row by row
            packed, count = None, -1
        if count == 0:
            return {}
        if packed is not None:
            parts = packed.split(SEPARATOR)
            if len(parts) == 2 * count:  # no value contained the separator
                it = iter(parts)
                return dict(zip(it, it))
        return dict(self.db.execute(f"SELECT {a}, {b} FROM {table} WHERE {where}", args))

    def stage_state(self, stage: str) -> tuple[str, str, list[str], list[str], list[str], str] | None:
        """The recorded clean state of a clip stage: (static digest, input fingerprint, output
        clips, their digests, their units, the blob-store signature under which those blobs were
        last known to exist). Any later change to the stage's heads deletes it."""
        row = self.db.execute("SELECT static, inputs, clips, digests, parents, cas FROM stage_state WHERE stage=?",
                              (stage,)).fetchone()
        if row is None:
            return None
        static, inputs, clips, digests, parents, cas = row
        split = (lambda text: text.split(SEPARATOR) if text else [])
        return static, inputs, split(clips), split(digests), split(parents), cas

    def put_stage_state(self, stage: str, static: str, inputs: str, outputs: dict[str, str],
                        parents: dict[str, str] | None) -> None:
        clips = sorted(outputs)
        if any(SEPARATOR in c for c in clips) or (parents and any(SEPARATOR in u for u in parents.values())):
            return
        with self:
            self.db.execute("INSERT OR REPLACE INTO stage_state VALUES(?,?,?,?,?,?,?)",
                            (stage, static, inputs, SEPARATOR.join(clips), SEPARATOR.join(outputs[c] for c in clips),
                             SEPARATOR.join(parents[c] for c in clips) if parents else "", ""))

    def confirm_stage_states(self, signature: str, previous: str, stages: Iterable[str]) -> None:
        """After a run (which only adds blobs): states whose blobs were known to exist under
        ``previous``, or were checked during the run, are known to exist under ``signature``."""
        stages = list(stages)
        with self:
            self.db.execute("UPDATE stage_state SET cas=? WHERE cas=? AND cas!=''", (signature, previous))
            self.db.executemany("UPDATE stage_state SET cas=? WHERE stage=?", [(signature, st) for st in stages])

    def head_keys(self, stage: str) -> dict[str, str]:
        """unit -> key of the stage's heads with status ok."""
        return self._pairs("heads", "unit", "key", "stage=? AND status='ok'", (stage,))

    def artifact_sizes(self, digests: list[str]) -> dict[str, int]:
        """digest -> stored bytes, for the digests the manifest knows."""
        found: dict[str, int] = {}
        for i in range(0, len(digests), 900):
            chunk = digests[i:i + 900]
            marks = ",".join("?" * len(chunk))
            found.update(self.db.execute(f"SELECT digest, nbytes FROM artifacts WHERE digest IN ({marks})", chunk))
        return found

    def outputs(self, stage: str) -> dict[str, str]:
        """clip -> digest of the stage's current outputs."""
        return self._pairs("outputs", "clip", "digest", "stage=?", (stage,))

    def output_units(self, stage: str) -> list[tuple[str, str]]:
        """(clip, unit) of every current output of a stage."""
        return list(self.db.execute("SELECT clip, unit FROM outputs WHERE stage=?", (stage,)))

    def outputs_by_unit(self, stage: str) -> dict[str, list[tuple[str, str]]]:
        result: dict[str, list[tuple[str, str]]] = {}
        for clip, digest, unit in self.db.execute("SELECT clip, digest, unit FROM outputs WHERE stage=?", (stage,)):
            result.setdefault(unit, []).append((clip, digest))
        return result

    def action(self, key: str) -> dict[str, Any] | None:
        cur = self.db.execute("SELECT * FROM actions WHERE key=?", (key,))
        row = cur.fetchone()
        if row is None:
            return None
        return dict(zip([c[0] for c in cur.description], row))

    def action_outputs(self, key: str) -> list[tuple[str, str]]:
        return list(self.db.execute("SELECT clip, digest FROM action_outputs WHERE key=? ORDER BY clip", (key,)))

    def action_inputs(self, key: str) -> list[tuple[str, str, str | None]]:
        """(port, clip, digest) rows of one action."""
        return list(self.db.execute(
            "SELECT port, clip, digest FROM action_inputs WHERE key=? ORDER BY port, clip", (key,)))

    def known_actions(self, keys: Iterable[str]) -> set[str]:
        keys = list(keys)
        found: set[str] = set()
        for i in range(0, len(keys), 900):
            chunk = keys[i:i + 900]
            marks = ",".join("?" * len(chunk))
            found.update(k for (k,) in self.db.execute(f"SELECT key FROM actions WHERE key IN ({marks})", chunk))
        return found

    def document(self, digest: str) -> Any:
        row = self.db.execute("SELECT body FROM documents WHERE digest=?", (digest,)).fetchone()
        return json.loads(row[0]) if row else None

    def quarantine_record(self, stage: str, key: str) -> dict[str, Any] | None:
        row = self.db.execute("SELECT inputs FROM quarantine WHERE stage=? AND key=?", (stage, key)).fetchone()
        return json.loads(row[0]) if row else None

    def quarantined(self, stage: str) -> dict[str, str]:
        return dict(self.db.execute("SELECT unit, key FROM quarantine WHERE stage=?", (stage,)))

    def source_memo(self, source: str) -> dict[str, tuple[str, str]]:
        """rel path -> (file identity "size:mtime_ns:inode", content digest)."""
        packed = self._pairs("source_files", "rel", "size || ':' || mtime_ns || ':' || inode || ' ' || digest",
                             "source=?", (source,))
        return {rel: (v[:-65], v[-64:]) for rel, v in packed.items()}

    # -- writes (coordinator only) ------------------------------------------------------
    def put_document(self, digest: str, kind: str, body: Any) -> None:
        self.db.execute("INSERT OR IGNORE INTO documents VALUES(?,?,?)",
                        (digest, kind, json.dumps(body, sort_keys=True, separators=(",", ":"))))

    def update_source_memo(self, source: str, rows: list[tuple[str, int, int, int, str]],
                           removed: Iterable[str]) -> None:
        with self:
            self.db.executemany("INSERT OR REPLACE INTO source_files VALUES(?,?,?,?,?,?)",
                                [(source, *r) for r in rows])
            self.db.executemany("DELETE FROM source_files WHERE source=? AND rel=?", [(source, r) for r in removed])

    def commit_successes(self, records: list[ActionRecord], run_id: int) -> list[ActionRecord]:
        """Record executed actions and make each its unit's head (inside a transaction), with a
        few statements per batch. Returns the records whose key had been executed before with
        different output bytes: their stage is not deterministic (the new outputs replace the old)."""
        if not records:
            return []
        db = self.db
        before: dict[str, list[tuple[str, str]]] = {}
        keys = [r.key for r in records]
        for i in range(0, len(keys), 900):
            chunk = keys[i:i + 900]
            rows = db.execute(f"SELECT key, clip, digest FROM action_outputs WHERE key IN ({','.join('?' * len(chunk))})"
                              " ORDER BY key, clip", chunk)
            for key, clip, digest in rows:
                before.setdefault(key, []).append((clip, digest))
        changed = [r for r in records if r.key in before
                   and before[r.key] != sorted((c, d) for c, d, _, _ in r.outputs)]
        db.executemany("INSERT OR REPLACE INTO actions VALUES(?,?,?,?,?,?,?,?,?,?,?)",
                       [(r.key, r.stage, r.unit, r.stage_version, r.code_digest, r.params_digest, r.env_digest,
                         r.schema, r.schema_version, run_id, r.seconds) for r in records])
        db.executemany("INSERT OR IGNORE INTO action_inputs VALUES(?,?,?,?,?)",
                       [(r.key, port, clip, ref, digest) for r in records for port, clip, ref, digest in r.inputs])
        db.executemany("DELETE FROM action_outputs WHERE key=?", [(k,) for k in keys if k in before])
        db.executemany("INSERT INTO action_outputs VALUES(?,?,?)",
                       [(r.key, clip, digest) for r in records for clip, digest, _, _ in r.outputs])
        db.executemany("INSERT OR IGNORE INTO artifacts VALUES(?,?,?)",
                       [(digest, nbytes, codec) for r in records for _, digest, nbytes, codec in r.outputs])
        stages = {r.stage for r in records}
        db.executemany("DELETE FROM stage_state WHERE stage=?", [(st,) for st in stages])
        db.executemany("INSERT OR REPLACE INTO heads VALUES(?,?,?,?,?)",
                       [(r.stage, r.unit, r.key, "ok", run_id) for r in records])
        db.executemany("DELETE FROM outputs WHERE stage=? AND unit=?", [(r.stage, r.unit) for r in records])
        db.executemany("INSERT INTO outputs VALUES(?,?,?,?)",
                       [(r.stage, clip, digest, r.unit) for r in records for clip, digest, _, _ in r.outputs])
        db.executemany("DELETE FROM quarantine WHERE stage=? AND unit=?", [(r.stage, r.unit) for r in records])
        return changed

    def set_head(self, stage: str, unit: str, key: str, outputs: list[tuple[str, str]], run_id: int) -> None:
        db = self.db
        db.execute("DELETE FROM stage_state WHERE stage=?", (stage,))
        db.execute("INSERT OR REPLACE INTO heads VALUES(?,?,?,?,?)", (stage, unit, key, "ok", run_id))
        db.execute("DELETE FROM outputs WHERE stage=? AND unit=?", (stage, unit))
        db.executemany("INSERT INTO outputs VALUES(?,?,?,?)", [(stage, c, d, unit) for c, d in outputs])
        db.execute("DELETE FROM quarantine WHERE stage=? AND unit=?", (stage, unit))

    def commit_failure(self, stage: str, unit: str, key: str, run_id: int, error_type: str, message: str,
                       traceback: str, inputs: dict[str, Any]) -> None:
        db = self.db
        db.execute("DELETE FROM stage_state WHERE stage=?", (stage,))
        db.execute("INSERT OR REPLACE INTO heads VALUES(?,?,?,?,?)", (stage, unit, key, "quarantined", run_id))
        db.execute("DELETE FROM outputs WHERE stage=? AND unit=?", (stage, unit))
        db.execute("INSERT OR REPLACE INTO quarantine VALUES(?,?,?,?,?,?,?,?)",
                   (stage, unit, key, run_id, error_type, message, traceback,
                    json.dumps(inputs, sort_keys=True, separators=(",", ":"))))

    def clip_owner(self, stage: str, clips: list[str], unit: str) -> tuple[str, str] | None:
        """The first of ``clips`` that another unit of ``stage`` already outputs, with that unit."""
        for clip in clips:
            row = self.db.execute("SELECT unit FROM outputs WHERE stage=? AND clip=? AND unit!=?",
                                  (stage, clip, unit)).fetchone()
            if row:
                return clip, row[0]
        return None

    def drop_unit(self, stage: str, unit: str) -> None:
        self.db.execute("DELETE FROM stage_state WHERE stage=?", (stage,))
        self.db.execute("DELETE FROM heads WHERE stage=? AND unit=?", (stage, unit))
        self.db.execute("DELETE FROM outputs WHERE stage=? AND unit=?", (stage, unit))
        self.db.execute("DELETE FROM quarantine WHERE stage=? AND unit=?", (stage, unit))

    def workspace_id(self) -> str:
        """A random name for this workspace, made once (the name of its refs in a shared blob store)."""
        import secrets

        row = self.db.execute("SELECT value FROM meta WHERE key='workspace_id'").fetchone()
        if row is None:
            with self:
                self.db.execute("INSERT OR IGNORE INTO meta VALUES('workspace_id', ?)", (secrets.token_hex(8),))
            row = self.db.execute("SELECT value FROM meta WHERE key='workspace_id'").fetchone()
        return row[0]

    def referenced_digests(self) -> set[str]:
        """Every digest a current output points to."""
        return {d for (d,) in self.db.execute("SELECT digest FROM outputs")}

    def forget_stage(self, stage: str) -> int:
        """Drop every head, output, quarantine record and note of ``stage`` (one that no DAG
        defines any more), so ``gc`` can free its blobs; the action cache stays. Returns the
        number of outputs dropped."""
        with self:
            (count,) = self.db.execute("SELECT count(*) FROM outputs WHERE stage=?", (stage,)).fetchone()
            for table in ("stage_state", "heads", "outputs", "quarantine", "stage_notes"):
                self.db.execute(f"DELETE FROM {table} WHERE stage=?", (stage,))
        return count

    def stages_with_outputs(self) -> dict[str, int]:
        """stage -> how many outputs it has."""
        return dict(self.db.execute("SELECT stage, count(*) FROM outputs GROUP BY stage ORDER BY stage"))

    # -- inspection ---------------------------------------------------------------------
    def dump_content(self) -> dict[str, list[tuple[Any, ...]]]:
        """Sorted rows of every content table, run-metadata columns removed (for parity tests)."""
        dump: dict[str, list[tuple[Any, ...]]] = {}
        for table in CONTENT_TABLES:
            cur = self.db.execute(f"SELECT * FROM {table}")
            names = [c[0] for c in cur.description]
            keep = [i for i, n in enumerate(names) if n not in RUN_METADATA_COLUMNS]
            dump[table] = sorted(tuple(row[i] for i in keep) for row in cur)
        return dump
