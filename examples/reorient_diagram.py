"""Wire the re-orientation diagram by hand, simulate it with Drake's Simulator, and read its
ports: the same systems `tanview reorient` uses, without the CLI.

    python examples/reorient_diagram.py         # about 30 s at 640x480; prints the phases
"""

import numpy as np

from tanview_drake import build_reorientation_diagram, load_scenario, simulate
from tanview_drake.systems.phases import phase_intervals

scenario = load_scenario(data="camera: {width: 320, height: 240}")  # quicker at low resolution
d = build_reorientation_diagram(scenario)
sim, context = simulate(d, scenario.initial_q(), max_time=60.0)

times, codes = d.logs["phase"].FindLog(context).sample_times(), d.logs["phase"].FindLog(context).data()[0]
for p in phase_intervals(times, codes, context.get_time()):
    print(f"{p['name']:16s} {p['start']:6.2f} s -> {p['end']:6.2f} s")
ev = d.evaluator.GetMyContextFromRoot(context)
print("C1, C2 =", d.evaluator.GetOutputPort("c_functions").Eval(ev))
J = d.controller.GetOutputPort("jacobian").Eval(d.controller.GetMyContextFromRoot(context)).reshape(2, 2)
print("controller's Jacobian estimate:\n", np.round(J, 4))
state = d.supervisor.state(d.supervisor.GetMyContextFromRoot(context))
print("final phase:", state.phase.key, state.reason)
