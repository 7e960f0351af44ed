"""The motionpipe engine: stages, DAGs, content-addressed caching, planning and execution.

It knows nothing about motion. Stage code lives in ``stages/``, schemas in ``schemas/``,
DAG wiring in ``dags/``.
"""

from .dag import Dag, Source
from .family import Family, family
from .schema import Array, Json, Schema
from .source_files import SourceFile
from .stage import Input, Notice, Stage, notice, stage

__all__ = ["Array", "Dag", "Family", "Input", "Json", "Notice", "Schema", "Source", "SourceFile", "Stage", "family", "notice", "stage"]
__version__ = "0.1.0"
