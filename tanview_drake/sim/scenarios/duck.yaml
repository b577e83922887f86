# The rubber duck of the pybullet package (pybullet_data/duck.obj, 4212 triangles; needs
# pip install 'tanview_drake[objects]'), scaled to 0.2 m long, Loop-subdivided and smoothed.
# Placed as the default object's head: the top of the duck's head, p (curvatures about 20 and
# 19 1/m), at O's (0, 0, 0.155) with its normal along O's +z and the beak along O's +x, so that
# the default mount and start pose put p on the rim, 35 deg from the rows. The default lights
# surround p, except lights[3], moved out from behind the tail (their centroid is 6 mm from p).
end_effector:
  object:
    kind: mesh
    mesh: pybullet_data://duck.obj
    scale: 0.12
    xyz: [-0.07579, -0.00479, -0.02421]
    rpy_deg: [90.395, -16.798, 180.000]
  lights:
    - [0.11, -0.02, 0.155]
    - [-0.11, 0.06, 0.175]
    - [0.04, -0.14, 0.225]
    - [-0.15, -0.10, 0.12]
    - [0.08, 0.20, 0.125]
contour_point:
  mode: image_point
  point_px: [319.0, 214.5]
  conic_half_arc_px: 25.0
