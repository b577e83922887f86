"""Render the station's camera at given joint angles, without dynamics: the arm is placed at each
pose (for grids of poses, re-tracking logged runs and checking the initial image)."""

from __future__ import annotations

import numpy as np

from .scenario import Scenario
from .station import make_station


class KinematicCamera:
    """The station's RgbdSensor image at joint angles `q` (set directly on the plant)."""

    def __init__(self, s: Scenario):
        self.s = s
        self.station, self.camera = make_station(s)
        self.context = self.station.CreateDefaultContext()
        self.plant = self.station.GetSubsystemByName("plant")
        self._pc = self.plant.GetMyMutableContextFromRoot(self.context)
        self.station.GetInputPort("joint_desired_state").FixValue(self.context, np.zeros(12))
        self._port = self.station.GetOutputPort("color_image")

    def render(self, q: np.ndarray) -> np.ndarray:
        """The RGBA image (h x w x 4, a copy) with the arm at joint angles `q` (rad)."""
        self.plant.SetPositions(self._pc, np.asarray(q, float))
        return np.array(self._port.Eval(self.context).data, copy=True)


__all__ = ["KinematicCamera"]
