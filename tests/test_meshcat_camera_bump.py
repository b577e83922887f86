"""Issue 14, fault 2 in Meshcat: after a camera bump the camera (frustum, optical ray, body) is
drawn at the knocked pose, not where it was at the start."""

import struct

import numpy as np
import pytest

from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_at, camera_model
from tanview_drake.systems.phases import Phase
from tanview_drake.viz import meshcat as visualization

BUMP = "camera: {width: 160, height: 120}\nfaults:\n  camera_bump: {t: 1.0, roll_deg: 3.0, shift_m: [0.02, -0.01, 0.0]}"


def _transform(m, path: str) -> np.ndarray:
    """The 4x4 transform Meshcat holds for `path` (its set_transform message: 16 doubles,
    column-major, each a msgpack float64)."""
    packed = m._GetPackedTransform(path)
    i = packed.index(b"matrix") + len(b"matrix") + 3  # the array header: 0xdc and a 2-byte length
    values = [struct.unpack(">d", packed[i + 9 * k + 1 : i + 9 * k + 9])[0] for k in range(16)]
    return np.array(values).reshape(4, 4).T


@pytest.fixture(scope="module")
def meshcat():
    return visualization.start_meshcat()


def test_the_camera_is_drawn_where_the_bump_moved_it(meshcat):
    s = load_scenario(data=BUMP)
    cam = camera_model(s)
    deco = visualization.SceneDecorations(meshcat, cam, len(s.end_effector.lights), scenario=s, q_home=s.initial_q())
    ctx = deco.CreateDefaultContext()
    deco.GetInputPort("plant_state").FixValue(ctx, np.r_[s.initial_q(), np.zeros(6)])
    deco.GetInputPort("phase").FixValue(ctx, [float(next(iter(Phase)).code)])
    deco.GetInputPort("tangent_fit").FixValue(ctx, {})
    for port in ("c_functions", "signed_residuals"):
        deco.GetInputPort(port).FixValue(ctx, np.ones(2))
    deco._draw_camera()
    start = cam.X_WC.GetAsMatrix4()
    for t, expected in ((0.5, cam), (1.5, camera_at(s, cam, 1.5))):
        deco._update_scene(ctx, t)
        # The camera's geometry is drawn in world coordinates at the start pose under /camera:
        # the world pose of its frame is /camera's transform times the start pose.
        drawn = _transform(meshcat, f"{visualization.ROOT}/camera") @ start
        np.testing.assert_allclose(drawn, expected.X_WC.GetAsMatrix4(), atol=1e-9)
    assert not np.allclose(camera_at(s, cam, 1.5).X_WC.GetAsMatrix4(), start)  # the bump moved it
