"""PUMA 560 kinematics (standard DH) and the URDF that realises them.

The numbers are Corke's Robotics Toolbox `models/DH/Puma560.py` in SI units. The URDF under
`models/puma/` is generated from these by `write_urdf` so that MultibodyPlant's flange frame is,
by construction, the DH product A1...A6 (tests hold the two together to 1e-9).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

DH_D = np.array([0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0])
DH_A = np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0])

# Joint limits of the PUMA 560 (degrees). The paper's arm was a PUMA 760 whose limits it does not
# give; we keep the 560's, so the 90 deg wrist bend that puts joint 6 on the optical ray leaves
# only 10 deg of joint-5 headroom on one side (see models/puma/puma560.urdf and the README).
LIMITS_DEG = np.array([[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]], float)
LIMITS_RAD = np.deg2rad(LIMITS_DEG)

JOINT_NAMES = [f"joint{i}" for i in range(1, 7)]

QZ_DEG = np.zeros(6)
QR_DEG = np.array([0, 90, -90, 0, 0, 0], float)
QN_DEG = np.array([0, 45, -180, 0, 45, 0], float)

# Link masses (kg) from Corke's model; inertias are approximated by solid cylinders below.
LINK_MASS = np.array([4.43, 17.4, 4.8, 0.82, 0.34, 0.09])


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


def dh_forward_kinematics(q: np.ndarray, upto: int = 6) -> np.ndarray:
    """Pose of DH frame `upto` (6 = flange) in the base frame, as a 4x4 matrix."""
    T = np.eye(4)
    for i in range(upto):
        T = T @ dh_transform(q[i], DH_D[i], DH_A[i], DH_ALPHA[i])
    return T


def within_limits(q_rad: np.ndarray, margin_rad: float = 0.0) -> np.ndarray:
    q = np.asarray(q_rad, float)
    return (q >= LIMITS_RAD[:, 0] + margin_rad) & (q <= LIMITS_RAD[:, 1] - margin_rad)


def _cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    ixx = m * (3 * r * r + h * h) / 12.0
    return ixx, ixx, 0.5 * m * r * r


# Illustration-only geometry (Meshcat, replays): a cylinder along each link's DH offsets (z by d,
# then x by a) and a housing on each joint axis, so that the links join at the joints.
PEDESTAL_TOP_M = DH_D[0] - 0.14  # joint 1's column rises from the pedestal to the shoulder
SEGMENT_RADIUS_M = {0: 0.10, 1: 0.075, 2: 0.06, 3: 0.055, 4: 0.045}  # link index (0 = base)
HOUSING_M = {
    1: (0.085, 0.05),
    2: (0.10, 0.24),
    3: (0.08, 0.14),
    4: (0.055, 0.06),
    5: (0.05, 0.11),
    6: (0.035, 0.03),
}  # joint i: (radius, length) of its housing, centred on link i's origin
LINK_RGBA = (0.80, 0.78, 0.72, 1.0)  # the 560's ivory
HOUSING_RGBA = (0.25, 0.36, 0.55, 1.0)  # joints in slate blue
PEDESTAL_RGBA = (0.40, 0.40, 0.43, 1.0)
# What the camera sees of the arm and of its pedestal (the `camera` visuals): near black, so that
# the arm behind the object borders its silhouette darkly (Step 3 segments by colour).
ARM_CAMERA_RGBA = (0.03, 0.03, 0.035, 1.0)
PEDESTAL_CAMERA_RGBA = (0.03, 0.03, 0.03, 1.0)


def link_segments(i: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (start, end) points, in link i's frame (0 = base), of the axes of link i's illustration
    cylinders, in order from joint i to joint i + 1: z by d_i, then x by a_i (DH row i's fixed part,
    whose end is the origin of joint i + 1). Links 5 and 6 (the spherical wrist) have none."""
    if i == 0:
        return [(np.zeros(3), np.array([0.0, 0.0, PEDESTAL_TOP_M]))]
    d, a = DH_D[i - 1], DH_A[i - 1]
    z0 = PEDESTAL_TOP_M if i == 1 else 0.0
    segments = []
    if d > 0:
        segments.append((np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, d])))
    if a > 0:
        segments.append((np.array([0.0, 0.0, d]), np.array([a, 0.0, d])))
    return segments


def housing_center(i: int) -> np.ndarray:
    """Centre of joint i's housing in link i's frame (on the joint axis; joint 1's on the pedestal)."""
    return np.array([0.0, 0.0, PEDESTAL_TOP_M if i == 1 else 0.0])


def _rgba(c: Sequence[float]) -> str:
    return " ".join(f"{v:g}" for v in c)


def _cylinder_visual(name: str, p0: np.ndarray, p1: np.ndarray, radius: float, material: str) -> str:
    """An illustration-only cylinder whose axis runs from p0 to p1 (along the link's z or x)."""
    mid, length = (p0 + p1) / 2, float(np.linalg.norm(p1 - p0))
    along_x = abs(p1[0] - p0[0]) > 0
    rpy = f"0 {np.pi / 2:.6f} 0" if along_x else "0 0 0"
    return (
        f'    <visual name="{name}"><origin xyz="{mid[0]:.5f} {mid[1]:.5f} {mid[2]:.5f}" rpy="{rpy}"/>'
        f'<geometry><cylinder radius="{radius:g}" length="{length:.5f}"/></geometry>'
        f'<material name="{material}"/><drake:perception_properties enabled="false"/></visual>'
    )


def _illustration(i: int) -> list[str]:
    lines = [
        _cylinder_visual(
            f"{'base' if i == 0 else f'link{i}'}_segment{k}",
            p0,
            p1,
            SEGMENT_RADIUS_M[i],
            "pedestal" if i == 0 else "link",
        )
        for k, (p0, p1) in enumerate(link_segments(i))
    ]
    if i > 0:
        r, h = HOUSING_M[i]
        c = housing_center(i)
        lines.append(_cylinder_visual(f"link{i}_joint{i}", c - [0, 0, h / 2], c + [0, 0, h / 2], r, "housing"))
    return lines


@dataclass(frozen=True)
class CameraSolid:
    """What the camera renders of one link (its `camera` visual), in the link's frame (link i's
    frame is DH frame i - 1 turned by q_i; 0 = the base): a cylinder along z from ``span[0]`` to
    ``span[1]``, a box along x over ``span`` with a square section of half side ``radius``, or a
    sphere at the origin. The one description of the arm's solids: the URDF's camera visuals
    (`urdf_text`) and the geometry tests on them (`sim.light_projector`) both read it."""

    name: str
    link: int
    shape: str  # "cylinder" | "box" | "sphere"
    span: tuple[float, float]
    radius: float


# (The values the README's renders were made with: the camera still sees the same arm.)
CAMERA_SOLIDS = (
    CameraSolid("pedestal", 0, "cylinder", (0.0, float(DH_D[0]) - 0.2), 0.09),
    CameraSolid("shoulder", 1, "cylinder", (-0.1, 0.1), 0.08),
    CameraSolid("upper arm", 2, "box", (0.0, float(DH_A[1])), 0.05),
    CameraSolid("elbow", 3, "cylinder", (0.0, float(DH_D[2])), 0.06),
    CameraSolid("forearm", 4, "cylinder", (0.04, float(DH_D[3]) - 0.04), 0.04),
    CameraSolid("wrist", 5, "sphere", (0.0, 0.0), 0.04),
    CameraSolid("flange", 6, "cylinder", (-0.02, 0.0), 0.03),
)


def _num(v: float) -> str:
    """A length for the URDF: rounded to 10 um (as the file has always had them), no trailing zeros."""
    text = f"{v:.5f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def _camera_visual(solid: CameraSolid, material: str) -> str:
    """`solid`'s URDF visual, rendered by the camera only."""
    name = "base_camera" if solid.link == 0 else f"link{solid.link}_camera"
    mid, length = _num(0.5 * (solid.span[0] + solid.span[1])), _num(solid.span[1] - solid.span[0])
    if solid.shape == "cylinder":
        geometry = f'<origin xyz="0 0 {mid}"/><geometry><cylinder radius="{_num(solid.radius)}" length="{length}"/>'
    elif solid.shape == "box":
        side = _num(2.0 * solid.radius)
        geometry = f'<origin xyz="{mid} 0 0" rpy="0 {np.pi / 2:.6f} 0"/><geometry><box size="{side} {side} {length}"/>'
    else:
        geometry = f'<origin xyz="0 0 0"/><geometry><sphere radius="{_num(solid.radius)}"/>'
    return (
        f'    <visual name="{name}">{geometry}</geometry><material name="{material}"/>'
        '<drake:illustration_properties enabled="false"/></visual>'
    )


def urdf_text() -> str:
    """URDF of the arm. Joint i turns about z of DH frame i-1; the fixed part of DH row i-1
    (Tz(d) Tx(a) Rx(alpha)) is the origin of joint i, so link i's frame is DH frame i after
    the rotation by q_i. The flange frame is a fixed frame carrying row 6's constant part.

    Each link has two visuals: dark `camera` geometry, the only geometry the camera renders (kept
    as it was when the README's figures were measured), and illustration-only geometry for
    Meshcat and replays (`link_segments` and the joint housings), invisible to the camera."""
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by tanview_drake.core.puma.write_urdf: PUMA 560 standard-DH kinematics (Corke),",
        "     SI units, with the PUMA 560's joint limits. The paper used a PUMA 760, whose limits it",
        "     does not give. The 560's +/-100 deg on joint 5 is kept, NOT widened: the 90 deg wrist",
        "     bend that puts joint 6 on the optical ray leaves 10 deg of joint-5 headroom on one side,",
        "     so sweeps and start poses that would pass the limit are refused or shown, never run.",
        "     Visuals: 'camera' geometry is what the camera renders (perception only); the rest is",
        "     illustration only (Meshcat): links along their DH offsets that join at the joints. -->",
        '<robot name="puma560" xmlns:drake="http://drake.mit.edu">',
        f'  <material name="puma_grey"><color rgba="{_rgba(ARM_CAMERA_RGBA)}"/></material>',
        f'  <material name="pedestal_grey"><color rgba="{_rgba(PEDESTAL_CAMERA_RGBA)}"/></material>',
        f'  <material name="link"><color rgba="{_rgba(LINK_RGBA)}"/></material>',
        f'  <material name="housing"><color rgba="{_rgba(HOUSING_RGBA)}"/></material>',
        f'  <material name="pedestal"><color rgba="{_rgba(PEDESTAL_RGBA)}"/></material>',
        '  <link name="base">',
        '    <inertial><mass value="50"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>',
        _camera_visual(CAMERA_SOLIDS[0], "pedestal_grey"),
        *_illustration(0),
        "  </link>",
    ]
    lengths = [0.2, DH_A[1], DH_D[2], DH_D[3], 0.08, 0.02]
    radii = [0.08, 0.06, 0.06, 0.04, 0.04, 0.03]
    parent = "base"
    origin = (0.0, 0.0, 0.0, 0.0)  # (a, d, alpha) of the previous DH row; joint 1 sits at the base
    for i in range(1, 7):
        ixx, iyy, izz = _cylinder_inertia(LINK_MASS[i - 1], radii[i - 1], lengths[i - 1])
        a, d, alpha = origin[0], origin[1], origin[2]
        lo, hi = LIMITS_RAD[i - 1]
        lines += [
            f'  <link name="link{i}">',
            f'    <inertial><mass value="{LINK_MASS[i - 1]}"/><inertia ixx="{ixx:.6g}" ixy="0" ixz="0" '
            f'iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>',
            _camera_visual(CAMERA_SOLIDS[i], "puma_grey"),
            *_illustration(i),
            "  </link>",
            f'  <joint name="joint{i}" type="revolute">',
            f'    <parent link="{parent}"/><child link="link{i}"/>',
            f'    <origin xyz="{a:.6f} 0 {d:.6f}" rpy="{alpha:.15f} 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lo:.12f}" upper="{hi:.12f}" effort="200" velocity="3"/>',
            '    <dynamics damping="0.5"/>',
            "  </joint>",
        ]
        parent = f"link{i}"
        origin = (DH_A[i - 1], DH_D[i - 1], DH_ALPHA[i - 1])
    for i in range(1, 7):
        lines += [
            f'  <transmission type="SimpleTransmission" name="transmission{i}">',
            f'    <actuator name="motor{i}"/><joint name="joint{i}"/><mechanicalReduction>1</mechanicalReduction>',
            "  </transmission>",
        ]
    lines += [
        '  <link name="flange"/>',
        '  <joint name="flange_joint" type="fixed">',
        '    <parent link="link6"/><child link="flange"/>',
        f'    <origin xyz="{origin[0]:.6f} 0 {origin[1]:.6f}" rpy="{origin[2]:.15f} 0 0"/>',
        "  </joint>",
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def write_urdf(path: str | os.PathLike) -> None:
    with open(path, "w") as f:
        f.write(urdf_text())
