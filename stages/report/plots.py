"""The report's figures: matplotlib's object API on the Agg canvas, each saved as SVG and PNG with
fixed metadata (no date, no software tag, a fixed SVG hash salt), so a rebuild gives the same bytes.

Each function returns the figure's base name (``NAME`` -> ``NAME.svg`` and ``NAME.png`` in the folder).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

RC = {"svg.hashsalt": "motionpipe-report", "svg.fonttype": "path", "font.size": 8.0, "axes.titlesize": 8.0,
      "font.family": "DejaVu Sans", "path.simplify": True}
PANELS_PER_FIGURE = 40  # classes per length-histogram figure (more classes: more figures)
BAR = "#4878a8"
GEN = "#d8823a"


def _save(fig: Any, folder: Path, name: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(folder / f"{name}.svg", format="svg", metadata={"Date": None})
    fig.savefig(folder / f"{name}.png", format="png", dpi=100, metadata={"Software": None})
    return name


def _figure(width: float, height: float, left: float = 0.6, bottom: float = 0.45, top: float = 0.3,
            right: float = 0.2) -> Any:
    """A figure with fixed margins in inches (no layout engine: fast, and the same every time)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height)
    return fig


def _label_margin(labels: list[str]) -> float:
    return 0.25 + 0.065 * max((len(t) for t in labels), default=4)


def class_counts(entry: dict[str, Any], folder: Path, name: str) -> str:
    """Horizontal bars: clips per class of one clip stage."""
    import matplotlib

    classes = entry["classes"]
    labels = [f"{c['id']} {c['name']}" for c in classes]
    with matplotlib.rc_context(RC):
        fig = _figure(6.0, 0.8 + 0.16 * len(classes), left=_label_margin(labels))
        ax = fig.add_subplot()
        ax.barh(range(len(classes)), [c["clips"] for c in classes], color=BAR)
        ax.set_yticks(range(len(classes)), labels)
        ax.set_ylim(len(classes) - 0.5, -0.5)
        ax.set_xlabel("clips")
        ax.set_title(f"{entry['stage']}: clips per class ({entry['space']})")
        return _save(fig, folder, name)


def _bins(lengths: list[int]) -> Any:
    import numpy as np

    lo, hi = (min(lengths), max(lengths)) if lengths else (0, 1)
    return np.linspace(lo, max(hi, lo + 1), 21)


def length_histograms(entry: dict[str, Any], folder: Path, name: str) -> list[str]:
    """Clip length (frames) histograms on shared bins, one row per class (each scaled to its own
    tallest bin, the count is in the label); one row of all clips when unlabelled."""
    import matplotlib
    import numpy as np

    groups = [(f"{c['id']} {c['name']} (n={c['clips']})", c["lengths"]) for c in entry["classes"]]
    if not groups:
        groups = [(f"all clips (n={entry['clips']})", entry["lengths"])]
    bins = _bins(entry["lengths"])
    fps = entry["fps"]
    unit = f"clip length (frames at {fps[0][0]:g} fps)" if len(fps) == 1 else "clip length (frames)"
    names = []
    for k in range(0, len(groups), PANELS_PER_FIGURE):
        chunk = groups[k:k + PANELS_PER_FIGURE]
        with matplotlib.rc_context(RC):
            fig = _figure(6.5, 0.9 + 0.32 * len(chunk), left=_label_margin([t for t, _ in chunk]))
            ax = fig.add_subplot()
            for row, (_, lengths) in enumerate(chunk):
                counts, _ = np.histogram(np.asarray(lengths, np.float64), bins=bins)
                scale = 0.85 / max(1, int(counts.max()))
                base = float(len(chunk) - 1 - row)
                ax.stairs(base + counts * scale, bins, baseline=base, fill=True, color=BAR)
            ax.set_yticks([len(chunk) - 1 - r for r in range(len(chunk))], [t for t, _ in chunk])
            ax.set_ylim(-0.1, len(chunk))
            ax.set_xlabel(unit)
            part = f" ({k // PANELS_PER_FIGURE + 1}/{(len(groups) - 1) // PANELS_PER_FIGURE + 1})" \
                if len(groups) > PANELS_PER_FIGURE else ""
            ax.set_title(f"{entry['stage']}: length distribution per class{part}")
            names.append(_save(fig, folder, f"{name}_{k // PANELS_PER_FIGURE}"))
    return names


def eval_lengths(entry: dict[str, Any], folder: Path, name: str) -> str:
    """Grouped bars: real vs generated mean length per class (as in the DSAG supplementary, Fig. 2)."""
    import matplotlib
    import numpy as np

    classes = entry["classes"]
    x = np.arange(len(classes), dtype=np.float64)
    with matplotlib.rc_context(RC):
        fig = _figure(max(4.0, 0.35 * len(classes) + 1.5), 3.4, bottom=1.2)
        ax = fig.add_subplot()
        nan = float("nan")  # a class without real (or generated) clips: no bar
        ax.bar(x - 0.2, [nan if c["real_mean"] is None else float(c["real_mean"]) for c in classes], 0.4,
               label="real", color=BAR)
        ax.bar(x + 0.2, [nan if c["generated_mean"] is None else float(c["generated_mean"]) for c in classes], 0.4,
               label="generated", color=GEN)
        ax.set_xticks(x, [str(c["name"]) for c in classes], rotation=60, ha="right")
        ax.set_ylabel("mean length (frames)")
        ax.set_title(f"{entry['stage']} [{entry['unit']}]: real vs generated mean length per class")
        ax.legend()
        return _save(fig, folder, name)


def timed_stages(stages: list[dict[str, Any]]) -> list[tuple[str, float]]:
    """(stage, compute seconds of its current outputs) for every stage with current units: what
    the workspace's results cost, whatever the last run did (a no-op run takes ~0 s a stage)."""
    return [(s["stage"], float(s["compute_seconds"])) for s in stages if s["ok"] + s["quarantined"] > 0]


def stage_times(stages: list[dict[str, Any]], folder: Path, name: str) -> str | None:
    """Horizontal bars: compute seconds per stage (``timed_stages``)."""
    import matplotlib

    timed = timed_stages(stages)
    if not timed:
        return None
    with matplotlib.rc_context(RC):
        fig = _figure(6.0, 0.8 + 0.16 * len(timed), left=_label_margin([s for s, _ in timed]))
        ax = fig.add_subplot()
        ax.barh(range(len(timed)), [v for _, v in timed], color=BAR)
        ax.set_yticks(range(len(timed)), [s for s, _ in timed])
        ax.set_ylim(len(timed) - 0.5, -0.5)
        ax.set_xlabel("compute seconds of the current outputs")
        ax.set_title("time per stage")
        return _save(fig, folder, name)


def make_all(data: dict[str, Any], folder: Path) -> dict[str, Any]:
    """Every figure of the report into ``folder/plots``; returns base names relative to ``folder``."""
    plots = Path(folder) / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {"classes": {}, "lengths": {}, "eval": {}}
    for entry in data["sources"]:
        if not entry["detail"]:
            continue
        stage = entry["stage"]
        if entry["classes"]:
            figures["classes"][stage] = "plots/" + class_counts(entry, plots, f"classes_{stage}")
        figures["lengths"][stage] = ["plots/" + n for n in length_histograms(entry, plots, f"lengths_{stage}")]
    for i, entry in enumerate(data["evaluations"]):
        if entry["classes"]:
            figures["eval"][i] = "plots/" + eval_lengths(entry, plots, f"eval_{entry['stage']}_{i:03d}")
    times = stage_times(data["stages"], plots, "stage_times")
    figures["times"] = "plots/" + times if times else None
    return figures
