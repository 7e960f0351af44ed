"""Schemas of the shard stages (``stages.steps.shards``; docs/shards.md).

``shard``: one tar shard's bytes and its offset index. A view ``v`` (``stages.shards.views.View``)
gets two schemas of its own, named and versioned after it: ``v_sample`` (the view's tensors plus
``meta``) and ``v_shard_set`` (the ``manifest`` plus one float32 vector per statistic).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pipeline.schema import Array, Json, Schema

if TYPE_CHECKING:
    from stages.shards.views import View

SHARD = Schema(name="shard", version="1", fields={"data": Array("uint8", (None,)), "index": Json()})


def sample_schema(view: View) -> Schema:
    """``<view>_sample``: each of the view's tensors as an array of its dtype and shape, plus ``meta``."""
    fields: dict[str, Any] = {name: Array(dtype, tuple(shape)) for name, (dtype, shape) in view.tensors.items()}
    fields["meta"] = Json()
    return Schema(name=f"{view.name}_sample", version=view.version, fields=fields)


def shard_set_schema(view: View) -> Schema:
    """``<view>_shard_set``: the ``manifest`` JSON plus one float32 vector per statistic of the view."""
    fields: dict[str, Any] = {"manifest": Json()}
    fields.update({name: Array("float32", (None,)) for name in view.stats})
    return Schema(name=f"{view.name}_shard_set", version=view.version, fields=fields)
