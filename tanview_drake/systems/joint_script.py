"""Motions composed around the strategy, not inside it: `JointScript` plays a fixed list of
blended joint moves once it is told to start (the accuracy experiment's move from the goal to a
run's start, explore's tangential and comparison sweeps after Step 8), and `StageSequencer` hands
the station the command of whichever stage of the run is current."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    InputPortIndex,
    LeafSystem,
    OutputPort,
    State,
)
from pydrake.systems.primitives import PortSwitch

from ..core import motion
from .phases import Phase


@dataclass(frozen=True)
class ScriptMove:
    """One blended move of a script, at a peak joint speed. The target is either absolute
    (`target`, 6 joint angles) or the pose the script started from with `joint` (0-based) moved
    by `offset`; it is kept `limit_margin` inside the joint limits. `settle`: hold this long
    afterwards before the next move (or before the script reports done)."""

    phase: Phase
    speed: float  # rad/s, peak of the quintic blend
    target: tuple[float, ...] | None = None
    joint: int | None = None
    offset: float = 0.0
    settle: float = 0.0

    def goal(self, q_origin: np.ndarray) -> np.ndarray:
        if self.target is not None:
            return np.asarray(self.target, float)
        q = np.array(q_origin, float)
        if self.joint is not None:
            q[self.joint] += self.offset
        return q


def joint_sweep(phase: Phase, joint: int, half_range: float, speed: float) -> list[ScriptMove]:
    """q -> q - r -> q + r -> q on one joint: the tangential motion (joint 4, the axis normal to
    T_p(S) after Step 8) or, for comparison, the same on another joint."""
    return [
        ScriptMove(phase, speed, joint=joint, offset=-half_range),
        ScriptMove(phase, speed, joint=joint, offset=half_range),
        ScriptMove(phase, speed, joint=joint, offset=0.0),
    ]


@dataclass(frozen=True)
class ScriptState:
    started: bool = False
    index: int = -1  # the move being played
    q_origin: tuple[float, ...] = ()  # where the script started
    move: motion.Move | None = None
    finished: bool = False

    def __deepcopy__(self, memo: dict) -> ScriptState:
        # Frozen and replaced whole at each change: Drake's clones of the state can share it.
        return self


class JointScript(LeafSystem):
    """Inputs: `start` (1: play when > 0.5, latched), `q_from` (12: the command it takes over from;
    its positions are where the script starts). Outputs: `joint_desired_state` (12), `phase` (1:
    the current move's phase code; `waiting_phase` before the start, DONE at the end), `done` (1).
    Until it starts it passes `q_from` through, so a stage waiting to take over holds the pose
    the previous stage commands."""

    def __init__(
        self,
        moves: Sequence[ScriptMove],
        joint_limits: np.ndarray,
        limit_margin: float = np.deg2rad(0.5),
        period: float = 1.0 / 30.0,
        waiting_phase: Phase | None = None,
    ):
        super().__init__()
        if not moves:
            raise ValueError("a JointScript needs at least one move")
        self.moves = tuple(moves)
        self._lo = np.asarray(joint_limits, float)[:, 0] + limit_margin
        self._hi = np.asarray(joint_limits, float)[:, 1] - limit_margin
        self.waiting_phase = waiting_phase or self.moves[0].phase
        self._start = self.DeclareVectorInputPort("start", 1)
        self._q_from = self.DeclareVectorInputPort("q_from", 12)
        self._state = self.DeclareAbstractState(AbstractValue.Make(ScriptState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        # The blend depends on time, the script's state and (before it starts) q_from: not on
        # Drake's default of every source, whose changes at each plant step would all mark it stale.
        self.DeclareVectorOutputPort(
            "joint_desired_state",
            12,
            self._calc_desired,
            prerequisites_of_calc={
                self.time_ticket(),
                self.abstract_state_ticket(self._state),
                self.input_port_ticket(self._q_from.get_index()),
            },
        )
        self.DeclareVectorOutputPort(
            "phase",
            1,
            lambda c, o: o.SetAtIndex(0, self.phase(c).code),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "done",
            1,
            lambda c, o: o.SetAtIndex(0, float(self._s(c).finished)),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def _s(self, context: Context) -> ScriptState:
        return context.get_abstract_state(self._state).get_value()

    def phase(self, context: Context) -> Phase:
        s = self._s(context)
        if s.finished:
            return Phase.DONE
        return self.moves[s.index].phase if s.started else self.waiting_phase

    def goal(self, k: int, q_origin: np.ndarray) -> np.ndarray:
        return np.clip(self.moves[k].goal(q_origin), self._lo, self._hi)

    def duration_bound(self, q_from: np.ndarray) -> float:
        """How long the script takes from `q_from` at most (for a run's time budget)."""
        total, q = 0.0, np.asarray(q_from, float)
        for m in self.moves:
            g = m.goal(q_from)  # unclipped: the limits near the real origin can only shorten it
            total += motion.blend_duration(q, g, m.speed) + m.settle
            q = g
        return total

    def _calc_desired(self, context: Context, output: BasicVector) -> None:
        s = self._s(context)
        if s.move is None:
            output.SetFromVector(self._q_from.Eval(context))
        else:
            output.SetFromVector(s.move.state(context.get_time()))

    def _begin(self, k: int, q_now: np.ndarray, s: ScriptState, t: float) -> ScriptState:
        goal = self.goal(k, np.asarray(s.q_origin))
        move = motion.Move(q_now, goal, t, motion.blend_duration(q_now, goal, self.moves[k].speed))
        return ScriptState(True, k, s.q_origin, move, False)

    def _update(self, context: Context, state: State) -> None:
        s, t = self._s(context), context.get_time()
        if s.finished:
            return
        if not s.started:
            if self._start.Eval(context)[0] > 0.5:
                q0 = np.array(self._q_from.Eval(context)[:6], float)
                s = self._begin(0, q0, ScriptState(q_origin=tuple(q0)), t)
                state.get_mutable_abstract_state(self._state).set_value(s)
            return
        if t < s.move.t0 + s.move.duration + self.moves[s.index].settle - 1e-9:
            return
        if s.index + 1 < len(self.moves):
            s = self._begin(s.index + 1, s.move.q_to, s, t)
        else:
            s = ScriptState(True, s.index, s.q_origin, s.move, True)
        state.get_mutable_abstract_state(self._state).set_value(s)


class StageSequencer(LeafSystem):
    """Inputs, for each stage i of a run in order: `joint_desired_state_i` (12), `phase_i` (1).
    Outputs: `joint_desired_state` (12) and `phase` (1) of the current stage, the first one that is
    not done; a failed stage stays current (the run ends there). When every stage is done, the
    last one's command and DONE. `stage` (abstract InputPortIndex): the current stage as the
    selector of a PortSwitch whose inputs 1..n are the stages' commands (`add_command_switch`).
    Stateless: a direct feedthrough."""

    def __init__(self, n_stages: int):
        super().__init__()
        self._q = [self.DeclareVectorInputPort(f"joint_desired_state_{i}", 12) for i in range(n_stages)]
        self._ph = [self.DeclareVectorInputPort(f"phase_{i}", 1) for i in range(n_stages)]
        phases = {self.input_port_ticket(p.get_index()) for p in self._ph}
        self.DeclareVectorOutputPort(
            "joint_desired_state",
            12,
            lambda c, o: o.SetFromVector(self._q[self.current(c)].Eval(c)),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self.DeclareVectorOutputPort(
            "phase", 1, lambda c, o: o.SetAtIndex(0, self.run_phase(c).code), prerequisites_of_calc=phases
        )
        # Depends on the phases only, which change at the stages' updates: the selector is
        # recomputed at the camera rate, not at every plant step as a command is.
        self.DeclareAbstractOutputPort(
            "stage",
            lambda: AbstractValue.Make(InputPortIndex(1)),
            lambda c, o: o.set_value(InputPortIndex(1 + self.current(c))),
            prerequisites_of_calc=phases,
        )

    def current(self, context: Context) -> int:
        for i, port in enumerate(self._ph):
            if Phase.from_code(port.Eval(context)[0]) is not Phase.DONE:
                return i
        return len(self._ph) - 1

    def run_phase(self, context: Context) -> Phase:
        return Phase.from_code(self._ph[self.current(context)].Eval(context)[0])


def add_command_switch(
    builder: DiagramBuilder, sequencer: StageSequencer, commands: Sequence[OutputPort]
) -> PortSwitch:
    """The current stage's command as a PortSwitch (C++) selected by `sequencer`'s `stage`: the
    command is read at every plant step, and through the switch that read costs no Python beyond
    the current stage's own."""
    switch = builder.AddSystem(PortSwitch(12))
    switch.set_name("stage_command")
    for i, port in enumerate(commands):
        builder.Connect(port, switch.DeclareInputPort(f"joint_desired_state_{i}"))
    builder.Connect(sequencer.GetOutputPort("stage"), switch.get_port_selector_input_port())
    return switch


__all__ = ["ScriptMove", "joint_sweep", "JointScript", "StageSequencer", "add_command_switch"]
