# The Stanford bunny of the pybullet package (pybullet_data/bunny.obj, 902 triangles; needs
# pip install 'tanview_drake[objects]'), scaled to 0.2 m long, Loop-subdivided and smoothed.
# Placed as the default object's head: a smooth point p on the middle of its back (curvatures
# about 38 and 21 1/m) at O's (0, 0, 0.155), its normal along O's +z and the head along O's +x,
# so that the default mount, start pose and lights (centred on p) put p on the rim at the start,
# 35 deg from the rows. p is picked in the image at its pixel: head_top would take the ears.
end_effector:
  object:
    kind: mesh
    mesh: pybullet_data://bunny.obj
    scale: 0.1
    xyz: [0.02742, 0.00029, 0.11091]
    rpy_deg: [91.102, -0.574, 89.989]
contour_point:
  mode: image_point
  point_px: [319.0, 214.5]
  # The back's curvature changes within the default 45 px arc (a conic fits it to 0.68 px RMS,
  # refused); a shorter arc fits it to 0.05 px.
  conic_half_arc_px: 25.0
