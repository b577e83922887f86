"""The PUMA model: the URDF's MultibodyPlant kinematics are the DH product, the committed URDF is
the generated one, and its joint limits are the 560's."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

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
    for name, qi in zip(puma.JOINT_NAMES, q, strict=True):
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
    assert URDF.read_bytes() == puma.urdf_text().encode(), (
        "models/puma/puma560.urdf differs from puma.urdf_text(): regenerate it with puma.write_urdf"
    )


def test_urdf_joint_limits_are_the_560s(arm):
    plant, _ = arm
    for name, (lo_deg, hi_deg) in zip(puma.JOINT_NAMES, puma.LIMITS_DEG, strict=True):
        joint = plant.GetJointByName(name)
        np.testing.assert_allclose(joint.position_lower_limits(), [np.deg2rad(lo_deg)], rtol=0, atol=1e-11)
        np.testing.assert_allclose(joint.position_upper_limits(), [np.deg2rad(hi_deg)], rtol=0, atol=1e-11)
    # the 560's numbers, not widened (joint 5: +/-100 deg)
    np.testing.assert_array_equal(puma.LIMITS_DEG[4], [-100, 100])
    np.testing.assert_array_equal(puma.LIMITS_DEG[2], [-225, 45])


def test_models_folder_is_a_drake_package():
    """models/package.xml lets Drake resolve package://tanview_models/ URLs to the committed URDF."""
    from pydrake.multibody.parsing import Parser

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(REPO / "models" / "package.xml"))
    assert parser.package_map().Contains("tanview_models")
    (instance,) = parser.AddModels(url="package://tanview_models/puma/puma560.urdf")
    plant.Finalize()
    assert [plant.GetJointByName(n, instance).name() for n in puma.JOINT_NAMES] == puma.JOINT_NAMES


# ---------------------------------------------------------------------------------------------
# The arm as Meshcat shows it


@pytest.fixture(scope="module")
def arm_with_geometry():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    station.add_puma(plant)
    plant.Finalize()
    return plant, scene_graph.model_inspector(), plant.CreateDefaultContext()


def _bodies(plant):
    return [plant.GetBodyByName(n) for n in ["base"] + [f"link{i}" for i in range(1, 7)]]


def _illustration(plant, inspector, ctx, body):
    """World (segment axis end points, housing centres) of the body's illustration cylinders."""
    X_WB = plant.EvalBodyPoseInWorld(ctx, body)
    segments, housings = [], []
    for gid in plant.GetVisualGeometriesForBody(body):
        if inspector.GetIllustrationProperties(gid) is None:
            continue
        shape, X_BG = inspector.GetShape(gid), inspector.GetPoseInFrame(gid)
        half = np.array([[0.0, 0.0, -shape.length() / 2], [0.0, 0.0, shape.length() / 2]])
        ends = X_WB.multiply(X_BG.multiply(half.T)).T
        (housings if "_joint" in inspector.GetName(gid) else segments).append(ends)
    return segments, housings


def test_arm_links_join_at_the_joints(arm_with_geometry):
    """In every configuration, each link's illustration meets the next one's within 3 mm, on the
    axis of the joint between them and inside that joint's housing; a link's own cylinders form
    one chain. (The wrist links have no length: their housings stand in for them.)"""
    plant, inspector, ctx = arm_with_geometry
    rng = np.random.default_rng(7)
    lo, hi = puma.LIMITS_RAD[:, 0], puma.LIMITS_RAD[:, 1]
    configs = [np.deg2rad(q) for q in (puma.QZ_DEG, puma.QR_DEG, puma.QN_DEG)] + [rng.uniform(lo, hi) for _ in range(8)]
    bodies = _bodies(plant)
    for q in configs:
        _set_joints(plant, ctx, q)
        parts = [_illustration(plant, inspector, ctx, b) for b in bodies]
        points = [np.vstack(seg) if seg else np.vstack([h.mean(axis=0) for h in hous]) for seg, hous in parts]
        for segments, _ in parts:
            for a, b in zip(segments, segments[1:], strict=False):
                assert np.min(np.linalg.norm(a[:, None] - b[None], axis=2)) < 1e-3, "a link's cylinders are apart"
        for k in range(len(bodies) - 1):
            gaps = np.linalg.norm(points[k][:, None] - points[k + 1][None], axis=2)
            i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
            assert gaps[i, j] < 3e-3, f"{bodies[k].name()} and {bodies[k + 1].name()} are {gaps[i, j]:.3f} m apart"
            meet = (points[k][i] + points[k + 1][j]) / 2
            X_WJ = plant.CalcRelativeTransform(
                ctx, plant.world_frame(), plant.GetJointByName(puma.JOINT_NAMES[k]).frame_on_child()
            )
            axis, off = X_WJ.rotation().matrix()[:, 2], meet - X_WJ.translation()
            assert np.linalg.norm(off - off.dot(axis) * axis) < 3e-3, f"off joint {k + 1}'s axis"
            housing = parts[k + 1][1][0]
            assert np.linalg.norm(meet - housing.mean(axis=0)) <= np.linalg.norm(housing[1] - housing[0]) / 2 + 1e-6


def test_camera_and_meshcat_see_different_geometry(arm_with_geometry):
    """The camera renders only the arm's dark `camera` visuals (the images the results were
    measured on); Meshcat only the illustration, which is coloured, not black."""
    plant, inspector, _ = arm_with_geometry
    n_ill = 0
    for body in _bodies(plant):
        for gid in plant.GetVisualGeometriesForBody(body):
            ill, per = inspector.GetIllustrationProperties(gid), inspector.GetPerceptionProperties(gid)
            assert (ill is None) != (per is None), inspector.GetName(gid)
            assert (per is not None) == inspector.GetName(gid).endswith("_camera")
            if ill is not None:
                n_ill += 1
                assert max(ill.GetProperty("phong", "diffuse").rgba[:3]) > 0.3
    assert n_ill >= 12
