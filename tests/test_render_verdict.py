"""`tanview render`'s verdict counts the lights a camera could see at the start pose: a light
hidden by the object (start_light_hidden, issue 10) is no tracking miss, and is marked so in
render.json; the tracked ones are held to issue 10's worst-light target too."""

import json
from pathlib import Path

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.cli.commands import render_and_report
from tanview_drake.experiments import public
from tanview_drake.sim.scenario import load_scenario

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"


def test_a_light_hidden_at_the_start_is_not_a_miss(tmp_path):
    data = render_and_report(load_scenario(FAMILY / "start_light_hidden.yaml"), tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "render.json").read_text())
    hidden = [entry for entry in saved["lights"] if not entry["visible"]]
    assert len(hidden) == 1 and not hidden[0]["valid"]
    assert saved["lights_visible"] == saved["visible_lights_tracked"] == saved["lights_tracked"] == 4
    checks = {c["name"]: c for c in saved["verdict"]["checks"]}
    assert checks["visible lights tracked"]["passed"] and checks["visible lights tracked"]["value"] == "4/4"
    assert saved["worst_error_px"] <= public.RENDER_TARGETS["worst_px"]
    assert "1 hidden" in data["table"]


def test_a_visible_light_not_tracked_or_a_far_one_misses():
    lights = [{"valid": True, "visible": True}] * 4
    base = {"lights": lights, "n_lights": 5, "lights_tracked": 4, "rms_error_px": 0.01}
    missed = public.render_verdict({**base, "lights_visible": 5, "visible_lights_tracked": 4, "worst_error_px": 0.02})
    far = public.render_verdict({**base, "lights_visible": 4, "visible_lights_tracked": 4, "worst_error_px": 0.25})
    ok = public.render_verdict({**base, "lights_visible": 4, "visible_lights_tracked": 4, "worst_error_px": 0.02})
    assert not missed["passed"] and not far["passed"] and ok["passed"]
