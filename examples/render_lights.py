"""Build the station, render the initial image and track the five lights on it.

python examples/render_lights.py            # writes out/examples/render/render.png
"""

from tanview_drake import load_scenario
from tanview_drake.experiments.render import render_tracked

scenario = load_scenario()  # the packaged default; pass a YAML file to change anything
report = render_tracked(scenario, "out/examples/render")
print(report["table"])
