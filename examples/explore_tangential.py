"""Re-orient, then move the viewpoint on T_p(S) by turning joint 4, and watch p stay on the rim
(with a comparison motion of joint 5, which is not normal to T_p(S)).

    python examples/explore_tangential.py      # a few minutes at 640x480; writes out/examples/explore
"""

from pathlib import Path

from tanview_drake import load_scenario
from tanview_drake.experiments import explore, outputs
from tanview_drake.viz import explore_figures

scenario = load_scenario()
result = explore.run_explore(scenario, range_deg=30.0, comparison_deg=10.0)
data = explore.write_outputs(result, "out/examples/explore")  # explore.json
if data.get("samples"):
    out = Path("out/examples/explore")
    outputs.save_figure(out / "explore.png", explore_figures.figure_stationarity(data))
    outputs.save_figure(out / "curvature.png", explore_figures.figure_curvature(data))
summary = result["summary"]
for key in sorted(summary):
    print(f"{key:45s} {summary[key]}")
print("outputs: out/examples/explore (explore.json, explore.png, curvature.png)")
