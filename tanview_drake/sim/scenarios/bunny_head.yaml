# The Stanford bunny (bunny.yaml: needs pip install 'tanview_drake[objects]'): the smooth contour
# point whose tangent is nearest -25 deg (bunny.yaml's back is +35 deg). Step 3 takes it on the
# upper rim of the ear, near (249, 158) px, a thin part whose contour's curvature changes along
# Step 3's conic arc: the conic tilts the tangent 0.86 deg off the true one (the ray-cast mesh
# silhouette tilts the same way over that arc), and the run converges 2.3 deg from the true tangent
# plane (README, mesh objects: a point that misses). Mount, colour and lights as bunny.yaml.
end_effector:
  object_rgba: [0.38, 0.19, 0.06, 1.0]
  object:
    kind: mesh
    mesh: pybullet_data://bunny.obj
    scale: 0.1
    xyz: [0.02650, 0.00017, 0.10709]
    rpy_deg: [99.145, -0.821, 89.868]
contour_point:
  mode: tangent_angle
  tangent_angle_deg: -25.0
  conic_half_arc_px: 25.0
