"""The motionpipe engine: stages, DAGs, content-addressed caching, planning and execution.

It knows nothing about motion. Stage code lives in ``stages/``, schemas in ``schemas/``,
DAG wiring in ``dags/``.
"""

from .dag import Dag, Source
from .schema import Array, Json, Schema
from .stage import Input, Stage, stage

__all__ = ["Array", "Dag", "Input", "Json", "Schema", "Source", "Stage", "stage"]
__version__ = "0.1.0"
