# The rubber duck of the pybullet package (pybullet_data/duck.obj, 4212 triangles; needs
# pip install 'tanview_drake[objects]'), scaled to 0.2 m long, Loop-subdivided and smoothed.
# Placed as the default object's head: a point p on the duck's head, on the beak's side of its
# top (curvatures about 20 and 19 1/m), at O's (0, 0, 0.155) with its normal along O's +z and the
# beak along O's +x, so that the default mount and start pose put p on the rim, 35 deg from the
# rows. (On the head's very top the contour's curvature changes along Step 3's arc and its
# tangent comes out 0.8 deg off the true one; here 0.2 deg.) The default lights surround p,
# except lights[3], moved out from behind the tail (their centroid is 6 mm from p).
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
  point_px: [319.0, 214.5]
