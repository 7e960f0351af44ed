"""Schemas of the BABEL stages (``stages.datasets.babel``): JSON tables on AMASS clips."""

from pipeline.schema import Json, Schema

BABEL_SEQUENCE = Schema(name="babel_sequence", version="1", body=Json())
BABEL_INDEX = Schema(name="babel_index", version="1", body=Json())
BABEL_ANNOTATION = Schema(name="babel_annotation", version="1", body=Json())  # {sequences, segments} of a clip
LABEL_INDEX = Schema(name="label_index", version="1", body=Json())
