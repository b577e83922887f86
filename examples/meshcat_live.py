"""Watch a re-orientation live in Meshcat (bound to localhost) and keep its replay.

python examples/meshcat_live.py            # open the printed URL in a browser
"""

from tanview_drake import load_scenario
from tanview_drake.cli.commands import reorient_and_report
from tanview_drake.viz.meshcat import start_meshcat

meshcat = start_meshcat("localhost")
print("Meshcat:", meshcat.web_url())
# The command's own composition: the run with Meshcat's Recorder as its hooks, then report.png,
# replay.html, summary.json.
summary = reorient_and_report(load_scenario(), "out/examples/meshcat", meshcat=meshcat, replay=True)
print(summary["table"])
print("replay: out/examples/meshcat/replay.html")
