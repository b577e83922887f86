"""`tanview reorient`: run the strategy (Steps 1-8) from the scenario's initial pose and evaluate
it against ground truth (its public JSON and table are `experiments.public`'s, the report figure
and the replay viz's)."""

from collections.abc import Callable

from ..evaluation.reorientation import evaluate_run
from ..sim.diagram import run_reorientation
from ..sim.scenario import Scenario


def reorient(
    s: Scenario,
    diagram_hook: Callable | None = None,
    before_run: Callable | None = None,
    after_run: Callable | None = None,
    realtime_rate: float | None = None,
    on_progress: Callable[[float, str], None] | None = None,
) -> dict:
    """Run Steps 1-8 from the scenario's initial pose and return run_reorientation's result.
    `diagram_hook`, `before_run(d)`, `after_run(d, context)` attach a viewer or recorder (e.g.
    viz.meshcat.Recorder's; the station itself gets no Meshcat); `on_progress(fraction, note)`."""
    prog = on_progress or (lambda f, note: None)
    r = run_reorientation(
        s,
        meshcat=None,
        # a default run takes about 30 s of simulated time
        on_progress=lambda t, ph: prog(min(0.95, t / 30.0), f"t={t:.0f}s {ph}"),
        diagram_hook=diagram_hook,
        before_run=before_run,
        after_run=after_run,
        realtime_rate=realtime_rate,
    )
    evaluate_run(s, r)
    prog(1.0, "done")
    return r
