"""The PUMA model: the URDF's MultibodyPlant kinematics are the DH product, the committed URDF is
the generated one, and its joint limits are the 560's."""
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from tanview_drake.core import puma
from tanview_drake.sim import station

REPO = Path(__file__).resolve().parent.parent
URDF = REPO / "models" / "puma" / "puma560.urdf"


@pytest.fixture(scope="module")
def arm():
    plant = MultibodyPlant(0.0)
    station.add_puma(plant)
    plant.Finalize()
    return plant, plant.CreateDefaultContext()


def _set_joints(plant, ctx, q):
    for name, qi in zip(puma.JOINT_NAMES, q):
        plant.GetJointByName(name).set_angle(ctx, float(qi))


def test_plant_flange_matches_dh_forward_kinematics(arm):
    plant, ctx = arm
    assert plant.num_positions() == 6
    flange = plant.GetFrameByName("flange")
    rng = np.random.default_rng(20240601)
    lo, hi = puma.LIMITS_RAD[:, 0], puma.LIMITS_RAD[:, 1]
    configs = [puma.QZ_DEG, puma.QR_DEG, puma.QN_DEG]
    configs = [np.deg2rad(q) for q in configs] + [rng.uniform(lo, hi) for _ in range(25)]
    for q in configs:
        assert puma.within_limits(q).all()
        _set_joints(plant, ctx, q)
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), flange)
        T = puma.dh_forward_kinematics(q)
        np.testing.assert_allclose(X.translation(), T[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(X.rotation().matrix(), T[:3, :3], rtol=0, atol=1e-9)


def test_intermediate_dh_frames_are_on_the_joint_axes(arm):
    """Joint i+1 turns about z of DH frame i: its frame on the parent link is DH frame i."""
    plant, ctx = arm
    q = np.deg2rad([10.0, 70.0, -100.0, 20.0, 60.0, -30.0])
    _set_joints(plant, ctx, q)
    for i in range(1, 6):
        joint = plant.GetJointByName(f"joint{i + 1}")
        X_WF = plant.CalcRelativeTransform(ctx, plant.world_frame(), joint.frame_on_parent())
        axis_W = X_WF.rotation().matrix() @ joint.revolute_axis()
        T = puma.dh_forward_kinematics(q, i)
        np.testing.assert_allclose(axis_W, T[:3, 2], atol=1e-9)
        # the joint frame on the parent link is DH frame i itself
        np.testing.assert_allclose(X_WF.GetAsMatrix4(), T, atol=1e-9)


def test_committed_urdf_is_the_generated_one():
    assert URDF.is_file()
    assert URDF.read_bytes() == puma.urdf_text().encode(), \
        "models/puma/puma560.urdf differs from puma.urdf_text(): regenerate it with puma.write_urdf"


def test_urdf_joint_limits_are_the_560s(arm):
    plant, _ = arm
    for name, (lo_deg, hi_deg) in zip(puma.JOINT_NAMES, puma.LIMITS_DEG):
        joint = plant.GetJointByName(name)
        np.testing.assert_allclose(joint.position_lower_limits(), [np.deg2rad(lo_deg)], rtol=0, atol=1e-11)
        np.testing.assert_allclose(joint.position_upper_limits(), [np.deg2rad(hi_deg)], rtol=0, atol=1e-11)
    # the 560's numbers, not widened (joint 5: +/-100 deg)
    np.testing.assert_array_equal(puma.LIMITS_DEG[4], [-100, 100])
    np.testing.assert_array_equal(puma.LIMITS_DEG[2], [-225, 45])


def test_package_xml_and_limit_comment():
    pkg = REPO / "models" / "package.xml"
    assert pkg.is_file()
    assert "<name>tanview_models</name>" in pkg.read_text()
    text = URDF.read_text()
    header = text.split("<robot", 1)[0]
    assert "PUMA 760" in header
    assert "joint 5" in header and "+/-100" in header
    assert "NOT widened" in header
