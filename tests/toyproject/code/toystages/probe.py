"""Reports the thread settings a worker runs with."""

import os

from pipeline import Input, Json, Schema, stage

REPORT = Schema(name="toy_report", version="1", body=Json())


@stage(name="threads", version="1", inputs={"raw": Input("raw")}, output=REPORT)
def threads(raw):
    import numpy  # noqa: F401  (imported after the worker initialiser pinned the variables)
    import torch

    return {"omp": os.environ.get("OMP_NUM_THREADS"), "mkl": os.environ.get("MKL_NUM_THREADS"),
            "torch": torch.get_num_threads(), "pid": 0}
