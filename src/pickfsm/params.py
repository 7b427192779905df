"""The base of every parameter model a file can set, and the bounded numbers they hold.

Every numeric field of a mission, a cell, a scenario or a component is a
strict, finite number with bounds that say what the field can mean:

- `Params` refuses unknown keys, NaN and ±inf (`allow_inf_nan=False`), and is frozen;
- numbers are strict: `true`, `yes` or `"5"` are not numbers (YAML 1.1 would
  read `yes` as 1);
- each field states its own lower and upper bound (`Field(4.0, gt=0, le=MAX_FORCE_N)`);
  the upper bounds keep a value to what a cell, a controller and this machine
  can run (a 1e-9 s control period or a 20000x20000 camera would never finish).

Scalars use pydantic's `StrictFloat` / `StrictInt` with the bounds on their
`Field`; the element types below bound the members of tuples (positions, sizes).
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, Strict

# Bounds shared by many fields: generous for any pick-and-place cell, finite for the machine.
CELL_M = 10.0  # a coordinate or a length in the cell, m
MAX_FORCE_N = 1000.0
MAX_PRESSURE_KPA = 10_000.0
MAX_DURATION_S = 86_400.0  # a day
MAX_ANGLE_RAD = 4 * math.pi
MAX_PIXELS = 100_000.0
MAX_GAIN = 1e6  # gains, stiffnesses, ratios without a natural scale
MAX_COUNT = 1_000_000


class Params(BaseModel):
    """A parameter model read from a file: unknown keys, NaN and ±inf refused; frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# Members of tuples.
Coordinate = Annotated[float, Strict(), Field(ge=-CELL_M, le=CELL_M)]  # m, in a cell frame
Extent = Annotated[float, Strict(), Field(gt=0, le=CELL_M)]  # m, a size
Offset = Annotated[float, Strict(), Field(ge=-1.0, le=1.0)]  # m, a push or a slide
SignedForce = Annotated[float, Strict(), Field(ge=-MAX_FORCE_N, le=MAX_FORCE_N)]  # N, a component
Angle = Annotated[float, Strict(), Field(ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)]  # rad
Real = Annotated[float, Strict(), Field(ge=-MAX_GAIN, le=MAX_GAIN)]  # a coefficient, no unit
PositiveReal = Annotated[float, Strict(), Field(gt=0, le=MAX_GAIN)]
