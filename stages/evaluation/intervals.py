"""Summaries of repeated metric runs: the published "±" conventions and a true 95 % interval.

* ``actor_interval`` = 1.96 × np.var(values) (ddof 0): ACTOR ``src/evaluate/tables/easy_table.py``
  ``format_values``; a variance, not a confidence interval. ACTOR multiplies accuracy by 100 before
  taking it, so pass ``scale=100`` for accuracy to reproduce its tables.
* ``t2m_interval`` = 1.96 × np.std(values) / √n (ddof 0): T2M-GPT ``GPT_eval_multi.py`` /
  ``VQ_eval.py`` ("conf.").
* ``ci95`` = mean ± t_{0.975, n−1} · s / √n with s the ddof-1 std: the Student-t 95 % interval.
"""

from __future__ import annotations

import math

import numpy as np


def summarise(values, name: str | None = None, scale: float = 1.0) -> dict:
    """Mean, std and intervals of repeated runs (e.g. 20 seeds), as a JSON-ready dict.

    ``values`` are multiplied by ``scale`` first (ACTOR reports accuracy ×100). ``std`` is ddof 0
    (np.std default, as both references use); ``ci95`` uses the ddof-1 std and is None for n < 2.
    """
    vals = np.asarray(values, dtype=np.float64).ravel() * scale
    if vals.size == 0 or not np.isfinite(vals).all():
        raise ValueError(f"summarise({name!r}): need a non-empty list of finite values")
    n = int(vals.size)
    mean = float(vals.mean())
    std = float(vals.std())
    ci95 = None
    if n >= 2:
        import scipy.stats  # here, not at module level: scipy.stats is slow to import

        half = float(scipy.stats.t.ppf(0.975, n - 1) * vals.std(ddof=1) / math.sqrt(n))
        ci95 = [mean - half, mean + half]
    return {"name": name, "n": n, "mean": mean, "std": std,
            "actor_interval": float(1.96 * vals.var()),
            "t2m_interval": float(1.96 * std / math.sqrt(n)),
            "ci95": ci95, "scale": float(scale), "values": vals.tolist()}


def format_summary(summary: dict, kind: str = "ci95", digits: int = 3) -> str:
    """``"mean ± half-width"`` for ``kind`` in actor | t2m | ci95 (ci95 shows its half-width)."""
    if kind == "actor":
        half = summary["actor_interval"]
    elif kind == "t2m":
        half = summary["t2m_interval"]
    elif kind == "ci95":
        if summary["ci95"] is None:
            return f"{summary['mean']:.{digits}f}"
        half = (summary["ci95"][1] - summary["ci95"][0]) / 2.0
    else:
        raise ValueError(f"format_summary: kind must be actor, t2m or ci95, got {kind!r}")
    return f"{summary['mean']:.{digits}f} ± {half:.{digits}f}"
