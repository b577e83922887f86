# The Stanford bunny (bunny.yaml: needs pip install 'tanview_drake[objects]'), p on its chest,
# below the chin and above the front paws (tangent +56 deg at the start): smooth and convex over
# Step 3's 25 px arc, away from the ear, the paws and the lights. Mount, colour and lights as
# bunny.yaml (p is 8 cm from the lights' centroid, which the affine frame's error grows with).
end_effector:
  object_rgba: [0.38, 0.19, 0.06, 1.0]
  object:
    kind: mesh
    mesh: pybullet_data://bunny.obj
    scale: 0.1
    xyz: [0.02650, 0.00017, 0.10709]
    rpy_deg: [99.145, -0.821, 89.868]
contour_point:
  mode: image_point
  point_px: [222.3, 249.8]
  conic_half_arc_px: 25.0
