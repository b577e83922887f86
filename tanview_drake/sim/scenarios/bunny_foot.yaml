# The Stanford bunny (bunny.yaml: needs pip install 'tanview_drake[objects]'), p on the underside
# of the hind foot (tangent +25 deg at the start), a smooth convex stretch between the heel and the
# toes, with the arm behind it in the image. Mount, colour and lights as bunny.yaml.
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
  point_px: [287.8, 314.7]
  conic_half_arc_px: 25.0
