"""Schemas of the HumanML3D stages (``stages.datasets.humanml3d``, ``stages.steps.humanml3d_features``).

* ``hml_index_row``, ``hml_rows_by_source``, ``hml_splits``, ``hml_captions``: JSON tables of the
  joint rebuild (index rows, source clip -> rows, clip -> split, an original clip's captions);
* ``hml263``: ``features`` (T, 263) and ``joints`` (T, 22, 3) float32 of a clip, plus ``meta``;
* ``hml263_stats``: ``mean`` and ``std`` (263,) float32, plus ``meta``.
"""

from pipeline.schema import Array, Json, Schema

INDEX_ROW = Schema(name="hml_index_row", version="1", body=Json())
ROWS_BY_SOURCE = Schema(name="hml_rows_by_source", version="1", body=Json())
SPLITS = Schema(name="hml_splits", version="1", body=Json())
CAPTIONS = Schema(name="hml_captions", version="1", body=Json())

FEATURES = Schema(name="hml263", version="1",
                  fields={"features": Array("float32", ("T", 263)), "joints": Array("float32", ("T", 22, 3)),
                          "meta": Json()})
STATS = Schema(name="hml263_stats", version="1",
               fields={"mean": Array("float32", (263,)), "std": Array("float32", (263,)), "meta": Json()})
