"""Scale a vector by a factor (uses the helpers module)."""

from dataclasses import dataclass

from pipeline import Input, stage
from toystages.helpers import scale_values
from toystages.parse import VECTOR


@dataclass(frozen=True)
class ScaleParams:
    factor: float = 2.0


@stage(name="scale", version="1", inputs={"values": Input("parse")}, params=ScaleParams, output=VECTOR)
def scale(values, params):
    return scale_values(values, params.factor)
