"""Schemas of the training stages (``stages.training.records``, ``stages.steps.t2mgpt``; docs/training.md).

``model_checkpoint``: the state dict as deterministic ``np.savez`` bytes plus JSON ``meta``;
``t2mgpt_tokens``: one clip's VQ codes (int64) plus ``meta``.
"""

from pipeline.schema import Array, Json, Schema

CHECKPOINT = Schema(name="model_checkpoint", version="1",
                    fields={"weights": Array("uint8", (None,)), "meta": Json()})
TOKENS = Schema(name="t2mgpt_tokens", version="1", fields={"codes": Array("int64", (None,)), "meta": Json()})
