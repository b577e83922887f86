"""The accuracy experiment for a few runs with projected lights (fast studies; the README's
accuracy figures come from the rendered pipeline).

    python examples/accuracy_projected.py       # about 15 s
"""

import json

from tanview_drake import load_scenario
from tanview_drake.experiments.accuracy import run_accuracy

scenario = load_scenario()
result = run_accuracy(scenario, n_runs=3, camera="projected", noise_px=0.05, seed=1)
print(json.dumps(result["summary"], indent=1))
for run in result["runs"]:
    print(run["run"], "joint errors (deg, joints 4-6):", [round(e, 3) for e in run["joint_errors_deg"]])
