"""The documentation of a scenario field (`param`: meaning, unit, range) and the ranges numbers
may take. Its own module, with no dependency on the scenario, so that the scenario's parts kept in
other modules (`faults_image`) document their fields the same way without an import cycle."""

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Range", "param", "FINITE", "POSITIVE", "NON_NEGATIVE", "COLOUR", "COUNT", "INT32_MAX"]


@dataclass(frozen=True)
class Range:
    """The values a number may take: an interval with open or closed ends (None: unbounded).
    Every number must also be finite; NaN and infinity are never in range."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return not (self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi))

    def __str__(self) -> str:
        lo = "-inf" if self.lo is None else _num(self.lo)
        hi = "inf" if self.hi is None else _num(self.hi)
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}"


def _num(v: float) -> str:
    """A number as a user wrote it: integers in full, floats in their shortest form."""
    return str(int(v)) if isinstance(v, (int, np.integer)) else f"{v:g}"


FINITE = Range()
POSITIVE = Range(0.0, None, lo_open=True)
NON_NEGATIVE = Range(0.0)
COLOUR = Range(0.0, 1.0)
# Counts fit a 32-bit signed integer: numpy and Drake hold them as such (a budget of 1e20 updates
# would overflow there), and no run counts further.
INT32_MAX = 2**31 - 1
COUNT = Range(1, INT32_MAX)


def param(
    default: Any,
    doc: str,
    unit: str = "",
    range: Range | None = FINITE,
    *,
    choices: tuple[str, ...] = (),
    lengths: tuple[int, ...] = (),
    row_length: int = 0,
    min_rows: int = 0,
    also: str = "",
) -> Any:
    """A documented dataclass field. `doc` says what the field means (in the paper's terms),
    `unit` its unit ("" for a pure number or a count), `range` the interval of each number in it
    (None for text), `choices` the allowed words, `lengths` the allowed lengths of a vector,
    `row_length`/`min_rows` the shape of a list of vectors, `also` the conditions that involve
    other fields (checked by `validate` or `scenario_checks`, shown in the reference). The metadata does not change how
    pydrake's yaml_load_typed reads the field."""
    meta = {
        "doc": " ".join(doc.split()),
        "unit": unit,
        "range": range,
        "choices": tuple(choices),
        "lengths": tuple(lengths),
        "row_length": int(row_length),
        "min_rows": int(min_rows),
        "also": also,
        "switch": isinstance(default, bool),  # true or false: no unit, range or length
    }
    if isinstance(default, list):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)
