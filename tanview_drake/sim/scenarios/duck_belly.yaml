# The pybullet duck (duck.yaml: needs pip install 'tanview_drake[objects]'), p on the bottom of
# its body (tangent +7 deg at the start), a long smooth convex stretch with the arm behind it in
# the image: Step 3's colour segmentation takes the edge against the arm as against the black
# background (the arm's grey is far from the duck's chromaticity). Mount and lights as duck.yaml.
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
  point_px: [317.6, 386.9]
