"""Lineage of one clip for the report: its source file(s), every stage that made it, and every
stage downstream that used it, down to the shards (from the manifest's ``action_inputs`` edges).

Upstream, a port that fed one clip is followed; a port that fed a clip set (a statistic, a
group) is summarised as "N clips of STAGE". Downstream, consumers of each output are followed
until a global stage (whose consumers are everyone's). Nodes are listed in DAG order.
"""

from __future__ import annotations

from typing import Any

from schemas.clip import CLIP_SCHEMA
from stages.report.errors import ReportError

MAX_NODES = 200


def default_clip(db: Any, schemas: dict[str, str]) -> str | None:
    """The first clip id, in sorted order, among the outputs of clip-record stages (else of any stage)."""
    stages = sorted(s for s, schema in schemas.items() if schema == CLIP_SCHEMA.name)
    if stages:
        marks = ",".join("?" * len(stages))
        row = db.execute(f"SELECT MIN(clip) FROM outputs WHERE stage IN ({marks})", stages).fetchone()
    else:
        row = db.execute("SELECT MIN(clip) FROM outputs WHERE clip != '*'").fetchone()
    return row[0] if row else None


class _Walk:
    def __init__(self, db: Any, source_names: set[str]):
        self.db = db
        self.sources = source_names
        self.nodes: dict[tuple[str, ...], dict[str, Any]] = {}
        self.truncated = False

    def _add(self, node_id: tuple[str, ...], node: dict[str, Any]) -> bool:
        if node_id in self.nodes:
            return False
        if len(self.nodes) >= MAX_NODES:
            self.truncated = True
            return False
        self.nodes[node_id] = node
        return True

    def action_node(self, stage: str, clip: str, digest: str, unit: str, direction: str) -> tuple[str, ...] | None:
        row = self.db.execute("SELECT h.key, a.stage_version FROM heads h JOIN actions a ON a.key=h.key "
                              "WHERE h.stage=? AND h.unit=?", (stage, unit)).fetchone()
        node_id = ("action", stage, clip)
        added = self._add(node_id, {"kind": "action", "stage": stage, "unit": unit, "clip": clip, "digest": digest,
                                    "key": row[0] if row else None, "version": row[1] if row else None,
                                    "direction": direction, "inputs": []})
        return node_id if added else None

    def source_node(self, source: str, digest: str | None) -> tuple[str, ...]:
        row = self.db.execute("SELECT rel FROM source_files WHERE source=? AND digest=? ORDER BY rel LIMIT 1",
                              (source, digest)).fetchone()
        rel = row[0] if row else "?"
        node_id = ("source", source, rel)
        self._add(node_id, {"kind": "source", "stage": source, "clip": rel, "digest": digest, "direction": "source",
                            "inputs": []})
        return node_id

    def inputs(self, node_id: tuple[str, ...], follow: bool) -> list[tuple[str, ...]]:
        """Describe a node's inputs; with ``follow``, return the single-clip inputs to walk up to."""
        node = self.nodes[node_id]
        if not node.get("key"):
            return []
        by_port: dict[str, list[tuple[str, str, str | None]]] = {}
        for port, clip, ref, digest in self.db.execute(
                "SELECT port, clip, ref, digest FROM action_inputs WHERE key=? ORDER BY port, clip", (node["key"],)):
            by_port.setdefault(port, []).append((clip, ref, digest))
        upstream = []
        for port, rows in sorted(by_port.items()):
            if len(rows) > 1:
                refs = sorted({r for _, r, _ in rows})
                node["inputs"].append({"port": port, "text": f"{len(rows)} clips of {', '.join(refs)}"})
                continue
            clip, ref, digest = rows[0]
            if digest is None:
                node["inputs"].append({"port": port, "text": f"{ref} [{clip}]: absent (optional port)"})
            elif ref in self.sources:
                if follow:
                    upstream.append(self.source_node(ref, digest))
                row = self.db.execute("SELECT rel FROM source_files WHERE source=? AND digest=? ORDER BY rel "
                                      "LIMIT 1", (ref, digest)).fetchone()
                node["inputs"].append({"port": port, "text": f"source {ref}: {row[0] if row else clip}"})
            else:
                node["inputs"].append({"port": port, "text": f"{ref} [{clip}] {digest[:16]}"})
                row = self.db.execute("SELECT unit, digest FROM outputs WHERE stage=? AND clip=?", (ref, clip)).fetchone()
                if follow and row and row[1] == digest:
                    up = self.action_node(ref, clip, digest, row[0], "upstream")
                    if up:
                        upstream.append(up)
        return upstream

    def consumers(self, node_ids: list[tuple[str, ...]]) -> list[tuple[str, ...]]:
        """The outputs of the current actions that read any of ``node_ids`` (one scan of the
        lineage edges per call: the walk goes one level at a time)."""
        wanted = {(self.nodes[n]["stage"], self.nodes[n]["clip"], self.nodes[n]["digest"]) for n in node_ids}
        digests = sorted({w[2] for w in wanted})
        found_units: set[tuple[str, str]] = set()
        for i in range(0, len(digests), 900):
            chunk = digests[i:i + 900]
            rows = self.db.execute(
                "SELECT i.ref, i.clip, i.digest, h.stage, h.unit FROM action_inputs i JOIN heads h ON h.key=i.key "
                f"WHERE h.status='ok' AND i.digest IN ({','.join('?' * len(chunk))})", chunk)
            found_units.update((stage, unit) for ref, clip, digest, stage, unit in rows if (ref, clip, digest) in wanted)
        found = []
        for stage, unit in sorted(found_units):
            for clip, digest in self.db.execute("SELECT clip, digest FROM outputs WHERE stage=? AND unit=? "
                                                "ORDER BY clip", (stage, unit)).fetchall():
                new = self.action_node(stage, clip, digest, unit, "downstream")
                if new:
                    self.inputs(new, follow=False)
                    found.append(new)
        return found


def lineage(db: Any, clip: str, order: list[str], source_names: set[str]) -> dict[str, Any]:
    """The lineage of ``clip``: nodes (source files and stage outputs) in DAG order, each with its inputs."""
    starts = db.execute("SELECT stage, clip, digest, unit FROM outputs WHERE clip=? ORDER BY stage",
                        (clip,)).fetchall()
    if not starts:
        raise ReportError(f"no stage has an output for clip {clip!r}; pass --clip with a clip id the "
                          f"workspace holds (see 'motionpipe explain')")
    walk = _Walk(db, source_names)
    todo_up, todo_down = [], []
    for stage, c, digest, unit in starts:
        node_id = walk.action_node(stage, c, digest, unit, "clip")
        if node_id:
            todo_up.append(node_id)
            todo_down.append(node_id)
    while todo_up:
        node_id = todo_up.pop()
        if node_id[0] == "action":
            todo_up.extend(walk.inputs(node_id, follow=True))
    while todo_down:  # one level at a time; a global stage's consumers are not followed
        todo_down = walk.consumers([n for n in todo_down if walk.nodes[n]["unit"] != "*"])
    rank = {name: i for i, name in enumerate(order)}
    nodes = sorted(walk.nodes.values(), key=lambda n: (n["kind"] != "source", rank.get(n["stage"], len(rank)),
                                                       n["stage"], n["clip"]))
    return {"clip": clip, "nodes": nodes, "truncated": walk.truncated}


def annotate_shards(lin: dict[str, Any] | None, sets: list[dict[str, Any]]) -> None:
    """Give the lineage's shard nodes (``<view>_shards`` outputs ``<split>/<name>``) their file's
    sha256 and size from the view's shard set."""
    if not lin:
        return
    by_stage = {}
    for s in sets:
        by_stage[s["view"] + "_shards"] = {f"{sh['split']}/{sh['name']}": sh for sh in s["shards"]}
    for node in lin["nodes"]:
        shard = by_stage.get(node["stage"], {}).get(node["clip"])
        if shard:
            node["shard"] = {"sha256": shard["sha256"], "bytes": shard["bytes"], "samples": shard["samples"]}
