"""The report page: one static HTML file with inline CSS, no script, no external resource; images
by relative path (``plots/``, ``previews/``, ``eval/``); every text escaped."""

from __future__ import annotations

from html import escape
from typing import Any, Iterable

SECTIONS = [("overview", "Overview"), ("sources", "Sources"), ("quarantine", "Quarantine"), ("stages", "Stages"),
            ("shards", "Shards"), ("previews", "Previews"), ("evaluation", "Evaluation"), ("lineage", "Lineage")]

CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 78em; color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; } h3 { margin-top: 1.4em; }
nav a { margin-right: 1em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.85em; }
th, td { border: 1px solid #ddd; padding: 2px 6px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
code, .mono { font-family: ui-monospace, monospace; font-size: 0.9em; word-break: break-all; }
img.plot { max-width: 100%; border: 1px solid #eee; margin: 0.3em 0; }
.grid { display: flex; flex-wrap: wrap; gap: 0.8em; }
figure { margin: 0; border: 1px solid #eee; padding: 0.3em; font-size: 0.8em; max-width: 15em; }
figure img { max-width: 100%; }
.empty { color: #777; font-style: italic; }
.error { color: #a00; }
"""


def _e(value: Any) -> str:
    return escape(str(value), quote=True)


def _num(value: Any) -> str:
    if isinstance(value, float):
        if value != 0 and abs(value) < 0.01:  # three decimals would print 0 (a small FID, a fast stage)
            return f"{value:.3g}"
        text = f"{value:.3f}" if abs(value) < 1000 else f"{value:,.1f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    if isinstance(value, int):
        return f"{value:,}"
    return _e(value)


def _table(headers: list[str] | None, rows: Iterable[list[Any]], cls: str = "") -> str:
    head = "<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in headers) + "</tr></thead>" if headers else ""
    body = []
    for row in rows:
        cells = []
        for v in row:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                cells.append(f'<td class="n">{_num(v)}</td>')
            else:
                cells.append(f"<td>{v if isinstance(v, _Raw) else _e(v)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f'<table class="{cls}">{head}<tbody>' + "".join(body) + "</tbody></table>"


class _Raw(str):
    """Already-escaped HTML for a table cell."""


def _img(base: str, alt: str) -> str:
    return (f'<p><img class="plot" src="{_e(base)}.png" alt="{_e(alt)}"><br>'
            f'<a href="{_e(base)}.svg">SVG</a> · <a href="{_e(base)}.png">PNG</a></p>')


def _empty(text: str) -> str:
    return f'<p class="empty">{_e(text)}</p>'


def _fps(pairs: list[list[Any]]) -> str:
    """``20 (56), 30 (2)``: rates that print alike (20.0 and float32's 20.0000076) are merged."""
    merged: dict[str, int] = {}
    for v, n in pairs:
        text = f"{v:.5g}"
        merged[text] = merged.get(text, 0) + n
    return ", ".join(f"{text} ({n})" for text, n in merged.items())


def _overview(d: dict[str, Any]) -> str:
    run = d["last_run"] or {}
    rows = [["workspace", d["workspace"]], ["store", d["store"]], ["DAG", d["dag"]], ["runs", d["runs"]],
            ["blobs", f"{d['blobs'][0]:,} ({d['blobs'][1]:,} bytes)"]]
    if run:
        rows.append(["last run", f"run {run['run_id']} ({run['status']}): {run['executed']} executed, "
                                 f"{run['cached']} cached, {run['failed']} failed; started {run['started_utc']}"])
        rows.append(["last command", run["command"]])
    notes = "".join(f"<li>{_e(n)}</li>" for n in d["notes"])
    return _table(None, rows, "overview") + (f"<ul>{notes}</ul>" if notes else "")


def _sources(d: dict[str, Any], figures: dict[str, Any]) -> str:
    entries = d["sources"]
    if not entries:
        return _empty("no canonical clip records in this workspace (run the sources DAG: motionpipe run --dag sources)")
    rows = [[e["stage"], ", ".join(e["sources"]), ", ".join(e["reads"]), "yes" if e["reader"] else "",
             e["clips"], e["frames_total"], e["frames_min"], e["frames_median"], e["frames_max"], _fps(e["fps"]),
             ", ".join(f"{a} ({n})" for a, n in e["actors"]), e["space"] or "", len(e["classes"])]
            for e in entries]
    out = ["<p>Every stage whose outputs are canonical clip records (schema <code>clip</code>); "
           "frames are per clip at the clip's own rate. A detailed section follows for the first stage of "
           "each (source, label spaces) pair.</p>",
           _table(["stage", "source", "reads", "raw files", "clips", "frames", "min", "median", "max",
                   "fps (clips)", "actors (clips)", "class space", "classes"], rows, "sources")]
    for e in entries:
        if not e["detail"]:
            continue
        out.append(f'<h3 id="source-{_e(e["stage"])}">{_e(", ".join(e["sources"]))}: stage {_e(e["stage"])}</h3>')
        out.append(f"<p>{e['clips']:,} clips, {e['frames_total']:,} frames, fps {_e(_fps(e['fps']))}; actors "
                   f"{_e(', '.join(f'{a} ({n})' for a, n in e['actors']))}.</p>")
        images = []
        if e["classes"]:
            out.append(_table(["class id", "class", "clips", "mean frames", "min", "max"],
                              [[c["id"], c["name"], c["clips"], c["mean_frames"], c["min_frames"], c["max_frames"]]
                               for c in e["classes"]], "classes"))
            if e["unlabelled"]:
                out.append(f"<p>{e['unlabelled']} clips without a {_e(e['space'])} label.</p>")
            images.append(_img(figures["classes"][e["stage"]], f"clips per class of {e['stage']}"))
        else:
            out.append(_empty("no class labels in these clips"))
        images += [_img(base, f"length distribution of {e['stage']}") for base in figures["lengths"].get(e["stage"], [])]
        out.append('<div class="grid">' + "".join(images) + "</div>")
    return "\n".join(out)


def _quarantine(d: dict[str, Any]) -> str:
    rows = d["quarantine"]
    if not rows:
        return _empty("no quarantined clips")
    return f"<p>{len(rows)} quarantined unit(s); <code>motionpipe quarantine show CLIP</code> gives the traceback.</p>" + \
        _table(["stage", "clip", "error", "reason", "run", "files"],
               [[r["stage"], r["unit"], r["error_type"], r["message"], r["run_id"],
                 _Raw("<br>".join(_e(f) for f in r["files"]) + (f"<br>... {r['more_files']} more" if r["more_files"]
                                                                   else ""))] for r in rows], "quarantine")


def _stages(d: dict[str, Any], figures: dict[str, Any]) -> str:
    rows = [[s["stage"], s["schema"], s["granularity"], s["ok"], s["quarantined"], s["outputs"],
             s["last_run"] if s["last_run"] is not None else "", s["executed"], s["cached"], s["fresh"],
             s["cache_hits"], s["failed"], s["seconds"], s["compute_seconds"], s["runs"], s["executed_all"],
             s["cached_all"], s["seconds_all"]] for s in d["stages"]]
    out = [f"<p>{_e(d['run_stats_note'])}. Cache hits = restored (cached) + up to date; compute = the recorded "
           "seconds of the current outputs' actions.</p>",
           _table(["stage", "schema", "granularity", "ok", "quarantined", "outputs", "last run", "executed",
                   "cached", "up to date", "cache hits", "failed", "seconds", "compute s", "runs",
                   "executed (all runs)", "cached (all runs)", "seconds (all runs)"], rows, "stages")]
    if figures.get("times"):
        out.append(_img(figures["times"], "compute seconds per stage"))
    return "\n".join(out)


def _shards(d: dict[str, Any]) -> str:
    if not d["shard_sets"]:
        return _empty("no shard sets (run a DAG with dataset views; see docs/shards.md)")
    out = []
    for s in d["shard_sets"]:
        samples = ", ".join(f"{k} {v:,}" for k, v in sorted(s["samples"].items()))
        out.append(f'<h3 id="shards-{_e(s["view"])}">view {_e(s["view"])} (stage {_e(s["stage"])})</h3>'
                   f"<p>{_e(s['description'])}; samples: {_e(samples)}; {s['bytes']:,} bytes in "
                   f"{len(s['shards'])} shard(s).</p>")
        out.append(_table(["split", "shard", "samples", "bytes", "compression", "sha256"],
                          [[sh["split"], sh["name"], sh["samples"], sh["bytes"], sh["compression"],
                            _Raw(f'<span class="mono">{_e(sh["sha256"])}</span>')] for sh in s["shards"]], "shards"))
    return "\n".join(out)


def _previews(d: dict[str, Any]) -> str:
    if not d["previews"]:
        return _empty("no previews (run a DAG with preview stages, e.g. preview_humanact12: one GIF per class)")
    out = []
    for p in d["previews"]:
        out.append(f"<h3>stage {_e(p['stage'])}</h3>")
        if not p["items"]:
            out.append(_empty("no preview outputs"))
            continue
        figs = []
        for it in p["items"]:
            figs.append(f'<figure><img src="{_e(it["gif"])}" alt="preview of {_e(it["label"])}">'
                        f"<figcaption><b>{_e(it['label'])}</b> (class {_e(it['class_id'])})<br>"
                        f"clip <code>{_e(it['clip'])}</code>, {_e(it['frames'])} frames at {_e(it['fps'])} fps "
                        f"({_e(it['source'])}) · <a href=\"{_e(it['sheet'])}\">contact sheet</a></figcaption></figure>")
        out.append('<div class="grid">' + "".join(figs) + "</div>")
    return "\n".join(out)


def _evaluation(d: dict[str, Any], figures: dict[str, Any]) -> str:
    if not d["evaluations"]:
        return _empty("no evaluation (run an evaluation stage, schema eval_metrics, after training a model)")
    out = []
    for i, ev in enumerate(d["evaluations"]):
        out.append(f"<h3>stage {_e(ev['stage'])} [{_e(ev['unit'])}]</h3>")
        if ev["metrics"]:
            out.append(_table(["metric", "value", "95% interval", "n"],
                              [[m["name"], m["value"], _ci(m.get("ci95")), m.get("n") if m.get("n") is not None else ""]
                               for m in ev["metrics"]], "metrics"))
        if ev["classes"]:
            out.append(_table(["class id", "class", "real mean", "generated mean", "real clips", "generated clips"],
                              [[c["class_id"], c["name"], _mean(c["real_mean"]), _mean(c["generated_mean"]),
                                c["real_count"], c["generated_count"]] for c in ev["classes"]], "eval-lengths"))
            out.append(_img(figures["eval"][i], f"real vs generated length of {ev['stage']}"))
        if ev["stage_plot"]:
            out.append(f'<p>The stage\'s own plot:<br><img class="plot" src="{_e(ev["stage_plot"])}" '
                       f'alt="length plot of {_e(ev["stage"])}"></p>')
    return "\n".join(out)


def _mean(value: Any) -> Any:
    """A class's mean length; ``None`` (no clip of that set in the class) prints as a dash."""
    return "–" if value is None else float(value)


def _ci(value: Any) -> str:
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        return f"[{_num(float(value[0]))}, {_num(float(value[1]))}]"
    return ""


def _lineage(d: dict[str, Any]) -> str:
    lin = d["lineage"]
    if not lin:
        return _empty("no outputs to follow")
    rows = []
    for n in lin["nodes"]:
        what = "source file" if n["kind"] == "source" else n["direction"]
        out = n["clip"] if n["kind"] == "source" else f"[{n['unit']}] -> {n['clip']}"
        digest = n["digest"] or ""
        extra = ""
        if n.get("shard"):
            extra = (f"<br>shard file sha256 <span class=\"mono\">{_e(n['shard']['sha256'])}</span>, "
                     f"{n['shard']['bytes']:,} bytes, {n['shard']['samples']} samples")
        inputs = "<br>".join(f"{_e(i['port'])} &lt;- {_e(i['text'])}" for i in n["inputs"])
        rows.append([what, n["stage"], out, _Raw(f'<span class="mono">{_e(digest[:16])}</span>{extra}'),
                     _Raw(inputs)])
    head = (f"<p>Clip <code>{_e(lin['clip'])}</code>: its source files, the stages that made each of its outputs "
            "and every stage downstream that used them (to the first global stage), in DAG order. "
            "Inputs that are clip sets are counted, not followed. Any other clip: "
            "<code>motionpipe report --clip ID</code>.</p>")
    note = _empty(f"truncated at {len(lin['nodes'])} nodes") if lin["truncated"] else ""
    return head + _table(["step", "stage / source", "unit -> output", "digest", "inputs"], rows, "lineage") + note


def render(d: dict[str, Any], figures: dict[str, Any]) -> str:
    """The whole page."""
    nav = "".join(f'<a href="#{sid}">{_e(title)}</a>' for sid, title in SECTIONS)
    bodies = {"overview": _overview(d), "sources": _sources(d, figures), "quarantine": _quarantine(d),
              "stages": _stages(d, figures), "shards": _shards(d), "previews": _previews(d),
              "evaluation": _evaluation(d, figures), "lineage": _lineage(d)}
    sections = "\n".join(f'<section id="{sid}"><h2>{_e(title)}</h2>\n{bodies[sid]}\n</section>'
                         for sid, title in SECTIONS)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><link rel=\"icon\" href=\"data:,\">"
            f"<title>motionpipe report: {_e(d['workspace'])}</title><style>{CSS}</style></head>\n<body>\n"
            f"<h1>motionpipe report</h1>\n<nav>{nav}</nav>\n{sections}\n</body></html>\n")
