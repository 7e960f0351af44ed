"""Schema of the evaluation stages' outputs (``stages/steps/action_evaluation.py``).

``metrics``: the metrics JSON (model, dataset, evaluator, protocol, metrics, length_analysis; or
``skipped`` with the reason); ``length_plot_png``: the length-analysis plot (empty when skipped).
The HTML report reads every stage whose schema is named ``eval_metrics``.
"""

from pipeline.schema import Array, Json, Schema

EVAL_METRICS = Schema(name="eval_metrics", version="1",
                      fields={"metrics": Json(), "length_plot_png": Array("uint8", (None,))})
