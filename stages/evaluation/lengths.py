"""Sequence-length analysis (DSAG supplementary Fig. 2): per-class mean length of real vs generated
clips, as a table (:func:`length_table`) and a bar plot (:func:`length_plot_png`).

Lengths are in frames of the evaluated representation: the real clips' frame counts (DSAG views: the
length read from their length code, as for the generated clips) and the generated clips' lengths
(UM-CVAE always generates its fixed window, T = 64; DSAG: the steps of its length code <= 0.975).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np


def length_table(real_lengths, real_labels, gen_lengths, gen_labels, names: dict[int, str] | None = None
                 ) -> dict[str, Any]:
    """``{"classes": [{"class_id", "name", "real_mean", "generated_mean", "real_count",
    "generated_count"}, ...]}`` over the union of classes (sorted); a mean is ``None`` where the
    class has no clip of that set. Means in float64."""
    names = names or {}
    rl, ry = np.asarray(real_lengths, np.float64), np.asarray(real_labels, np.int64)
    gl, gy = np.asarray(gen_lengths, np.float64), np.asarray(gen_labels, np.int64)
    if rl.shape != ry.shape or gl.shape != gy.shape:
        raise ValueError(f"length_table: lengths and labels must match ({rl.shape} vs {ry.shape}, "
                         f"{gl.shape} vs {gy.shape})")
    rows = []
    for c in sorted(set(ry.tolist()) | set(gy.tolist())):
        r, g = rl[ry == c], gl[gy == c]
        rows.append({"class_id": int(c), "name": str(names.get(int(c), c)),
                     "real_mean": float(r.mean()) if r.size else None,
                     "generated_mean": float(g.mean()) if g.size else None,
                     "real_count": int(r.size), "generated_count": int(g.size)})
    return {"classes": rows}


def length_plot_png(table: dict[str, Any], title: str = "mean sequence length per class") -> bytes:
    """A grouped bar chart (real vs generated mean length per class) as PNG bytes: Agg backend, no
    date or software tag in the file, so the same table gives the same bytes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    rows = table["classes"]
    x = np.arange(len(rows), dtype=np.float64)
    real = [r["real_mean"] if r["real_mean"] is not None else 0.0 for r in rows]
    gen = [r["generated_mean"] if r["generated_mean"] is not None else 0.0 for r in rows]
    fig = Figure(figsize=(max(5.0, 0.35 * len(rows) + 2.0), 3.4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.bar(x - 0.2, real, width=0.4, label="real", color="#4477aa")
    ax.bar(x + 0.2, gen, width=0.4, label="generated", color="#ee6677")
    ax.set_xticks(x)
    ax.set_xticklabels([str(r["name"])[:18] for r in rows], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("mean length (frames)")
    ax.set_title(title, fontsize=8, wrap=True)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()
