"""Watch a re-orientation live in Meshcat (bound to localhost) and keep its replay.

    python examples/meshcat_live.py            # open the printed URL in a browser
"""
from tanview_drake.experiments import reorient as report
from tanview_drake.viz import meshcat as visualization
from tanview_drake.sim.scenario import load_scenario

meshcat = visualization.start_meshcat("localhost")
print("Meshcat:", meshcat.web_url())
summary = report.reorient_and_report(load_scenario(), "out/examples/meshcat", meshcat=meshcat, replay=True)
print(summary["table"])
print("replay: out/examples/meshcat/replay.html")
