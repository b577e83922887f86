"""The phases of a run, named once: the strategy's own (§4.1, Steps 1–8) and those of the joint
scripts the experiments compose around it (the accuracy experiment's move to its start, explore's
tangential and comparison motions). Each member carries the integer code put on `phase` ports and
logs, the label figures and the Meshcat legend show, and its colour (RGB in [0, 1])."""

from __future__ import annotations

import enum

import numpy as np


class Phase(enum.Enum):
    # Codes are the order of a run; they are what the `phase` logs hold, so they stay fixed.
    INIT = (0, "init (Step 1)", (0.55, 0.55, 0.55))
    RECORD_REFERENCE = (1, "record reference view", (0.55, 0.34, 0.29))
    MOVE_TO_START = (2, "move to the start pose", (0.74, 0.74, 0.13))
    SWEEP = (3, "sweep joint 4 (Step 2)", (0.12, 0.47, 0.71))
    SETTLE = (4, "settle (Step 2)", (0.45, 0.68, 0.86))
    BUILD_FRAME = (5, "affine frame (Step 2)", (0.58, 0.40, 0.74))
    MEASURE_TANGENT = (6, "contour tangent (Step 3)", (1.00, 0.50, 0.05))
    SERVO = (7, "servo joints 5, 6 (Steps 4-7)", (0.84, 0.15, 0.16))
    RESTORE_VIEW = (8, "restore view (Step 8)", (0.17, 0.63, 0.17))
    TANGENTIAL = (9, "tangential control", (0.09, 0.75, 0.81))
    COMPARISON = (10, "comparison sweep", (0.89, 0.47, 0.76))
    DONE = (11, "done", (0.05, 0.40, 0.10))
    FAILED = (12, "failed", (0.15, 0.15, 0.15))

    def __init__(self, code: int, label: str, color: tuple[float, float, float]):
        self.code = code
        self.label = label
        self.color = color

    @property
    def key(self) -> str:
        """The name results and figures use ("build_frame", ...)."""
        return self.name.lower()

    @property
    def terminal(self) -> bool:
        return self in (Phase.DONE, Phase.FAILED)

    @classmethod
    def from_code(cls, code: float) -> Phase:
        return _BY_CODE[int(round(code))]

    @classmethod
    def from_key(cls, key: str) -> Phase:
        return cls[key.upper()]


_BY_CODE = {p.code: p for p in Phase}

# The phases the ReorientationSupervisor itself goes through (Steps 1–8 and its two ends); the
# others belong to the joint scripts composed around it.
STRATEGY_PHASES = (
    Phase.INIT,
    Phase.SWEEP,
    Phase.SETTLE,
    Phase.BUILD_FRAME,
    Phase.MEASURE_TANGENT,
    Phase.SERVO,
    Phase.RESTORE_VIEW,
    Phase.DONE,
    Phase.FAILED,
)


def phase_intervals(times: np.ndarray, codes: np.ndarray, t_end: float | None = None) -> list[dict]:
    """A logged `phase` signal as [{name, start, end}], one entry per run of equal codes. A terminal
    phase (done, failed) is an instant: it starts and ends where it was entered."""
    out: list[dict] = []
    for t, c in zip(times, codes, strict=False):
        ph = Phase.from_code(c)
        if out and out[-1]["name"] == ph.key:
            continue
        if out:
            out[-1]["end"] = float(t)
        out.append({"name": ph.key, "start": float(t), "end": float(t)})
    if out and not Phase.from_key(out[-1]["name"]).terminal:
        out[-1]["end"] = float(t_end if t_end is not None else times[-1])
    return out


__all__ = ["Phase", "STRATEGY_PHASES", "phase_intervals"]
