"""Figure 4(a),(b) in a few lines: C1 and C2 over joints 5 and 6 around the pose where T_p(S)
projects to a row, from tracked rendered lights (a coarse 11x11 grid here).

    python examples/fig4_grid.py                # writes out/examples/fig4_grid.png
"""

from tanview_drake import load_scenario
from tanview_drake.experiments import accuracy, fig4, outputs
from tanview_drake.viz.fig4_figures import figure_surfaces

scenario = load_scenario(data="camera: {width: 320, height: 240}")
grid = fig4.compute_grid(scenario, accuracy.goal_pose(scenario), span_deg=20.0, n=11)
print(fig4.key_numbers(grid))
outputs.prepare_dir("out/examples")
outputs.save_figure("out/examples/fig4_grid.png", figure_surfaces(grid))
print("figure: out/examples/fig4_grid.png")
