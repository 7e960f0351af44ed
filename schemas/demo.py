"""Schemas of the demo DAG's outputs."""

from pipeline.schema import Array, Json, Schema

JOINTS = Schema(name="demo_joints", version="1", body=Array("float32", ("T", "J", 3)))
STATS = Schema(name="demo_stats", version="1",
               fields={"mean": Array("float32", ("J", 3)), "std": Array("float32", ("J", 3)),
                       "frames": Json(), "clips": Json()})
PACK = Schema(name="demo_pack", version="1",
              fields={"joints": Array("float32", ("N", "J", 3)), "clips": Json(), "lengths": Json()})
