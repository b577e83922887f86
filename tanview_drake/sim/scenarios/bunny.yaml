# The Stanford bunny of the pybullet package (pybullet_data/bunny.obj, 902 triangles; needs
# pip install 'tanview_drake[objects]'), scaled to 0.2 m long, Loop-subdivided and smoothed.
# Placed as the default object's head: a smooth point p on the middle of its back (curvatures
# about 37 and 26 1/m) at O's (0, 0, 0.155), its normal along O's +z and the head along O's +x,
# so that the default mount, start pose and lights (centred on p) put p on the rim at the start,
# 35 deg from the rows. p is picked in the image at its pixel: head_top would take the ears.
# A darker orange than the default: in this pose the bunny's flank faces the camera's light and
# the default colour saturates there, which Step 3's colour segmentation drops from the silhouette
# (only the rear half was left). Step 3's tangent at p depends on the shading: measured against
# the true one it is -0.1 deg off with this colour, +1.5 deg with [0.3, 0.15, 0.05].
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
  point_px: [319.0, 214.5]
  # Over the default 45 px arc a conic fits the contour to 3 px RMS (refused as not smooth); over
  # 25 px a conic fits the back to 0.02 px. (Where the contour's curvature changes fast, as
  # 1 cm further back, Step 3's tangent is 1-2 deg off the true one: p was chosen where not.)
  conic_half_arc_px: 25.0
