"""The toy DAG used by the engine tests."""

from toystages.parse import parse
from toystages.reduce import bucket, labelled, offset, positive, total
from toystages.scale import scale
from toystages.split import split, square

from pipeline import Dag, Source

dag = Dag("toy", sources=[Source("raw", pattern="*.txt"), Source("meta", pattern="*.json")],
          stages=[parse, scale, split, square, total, offset, bucket, labelled, positive])

from toystages.probe import threads  # noqa: E402

probe_dag = Dag("probe", sources=[Source("raw", pattern="*.txt")], stages=[threads])

from toystages.split import collide  # noqa: E402

collide_dag = Dag("collide", sources=[Source("raw", pattern="*.txt")], stages=[parse, scale, split, square, collide])

from toystages.union import either, pick  # noqa: E402

union_dag = Dag("union", sources=[Source("raw", pattern="*.txt"), Source("more", pattern="*.txt", optional=True)],
                stages=[either, pick])

from toystages.regroup import gather, per_group, sized, stamped  # noqa: E402

regroup_dag = Dag("regroup", sources=[Source("raw", pattern="*.txt")],
                  stages=[parse, gather, per_group, stamped, sized])

from toystages.partial import (extra_keep, extra_offset, extra_parse, extra_report, extra_total,  # noqa: E402
                               model_table, with_models)

partial_dag = Dag("partial", sources=[Source("raw", pattern="*.txt"), Source("extra", pattern="*.txt", optional=True),
                                      Source("models", pattern="*", optional=True, supplementary=True)],
                  stages=[parse, extra_parse, extra_keep, extra_total, extra_report, extra_offset, model_table,
                          with_models])

from toystages.family import Rule, weighted  # noqa: E402

family_dag = Dag("family", sources=[Source("raw", pattern="*.txt")],
                 stages=[parse, scale,
                         weighted.instance("doubled", inputs={"values": "parse"}, rule=Rule(2.0)),
                         weighted.instance("mixed", inputs={"a": "parse", "b": "scale"}, rule=Rule(0.5))])
