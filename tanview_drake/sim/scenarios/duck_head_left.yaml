# The pybullet duck (duck.yaml: needs pip install 'tanview_drake[objects]'), p on the front of its
# head, between the top and the beak (tangent about -15 deg), over a 25 px conic arc: the default
# 45 px reach the beak, where Step 3 finds the contour not smooth. Converges, but 0.73 deg from the
# true tangent plane: the contour's curvature changes along Step 3's conic arc here and the conic
# tilts its tangent 0.81 deg (a quadratic over the ray-cast mesh silhouette there tilts 0.5 deg).
# Mount and lights as duck.yaml.
end_effector:
  object:
    kind: mesh
    mesh: pybullet_data://duck.obj
    scale: 0.12
    xyz: [-0.09758, -0.00507, -0.00889]
    rpy_deg: [90.471, -26.880, -180.000]
  lights:
    - [0.11, -0.02, 0.155]
    - [-0.11, 0.06, 0.175]
    - [0.04, -0.14, 0.225]
    - [-0.15, -0.10, 0.12]
    - [0.08, 0.20, 0.125]
contour_point:
  mode: image_point
  point_px: [284.0, 206.0]
  conic_half_arc_px: 25.0
