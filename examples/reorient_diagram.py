"""Wire the re-orientation diagram by hand, simulate it with Drake's Simulator, and read its
ports: the same systems `tanview reorient` uses, without the CLI.

    python examples/reorient_diagram.py         # about 30 s at 640x480; prints the phases
"""
import numpy as np

from tanview_drake import build_reorientation_diagram, load_scenario, simulate

scenario = load_scenario(data="camera: {width: 320, height: 240}")  # quicker at low resolution
d = build_reorientation_diagram(scenario)
sim, context = simulate(d, scenario.initial_q(), max_time=60.0)

state = d.supervisor.GetOutputPort("supervisor_state").Eval(d.supervisor.GetMyContextFromRoot(context))
for name, start, end in state.log:
    print(f"{name:16s} {start:6.2f} s -> {end if end is not None else context.get_time():6.2f} s")
ev = d.evaluator.GetMyContextFromRoot(context)
print("C1, C2 =", d.evaluator.GetOutputPort("c_functions").Eval(ev))
J = d.controller.GetOutputPort("jacobian").Eval(d.controller.GetMyContextFromRoot(context)).reshape(2, 2)
print("controller's Jacobian estimate:\n", np.round(J, 4))
print("final phase:", state.phase, state.reason)
