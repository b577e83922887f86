# The mug of the pybullet package (pybullet_data/objects/mug.obj, 864 triangles, open at the
# top; needs pip install 'tanview_drake[objects]'), scaled to 0.24 m with its handle,
# Loop-subdivided and smoothed. Placed as the default object's head: the outer top of the handle,
# p (curvatures about 28 and 2 1/m), at O's (0, 0, 0.155) with its normal along O's +z, so that
# the default mount, start pose and lights (centred on p) put p on the rim, 35 deg from the rows.
# A darker colour than the default: the mug's wide side faces the camera's light, and the
# default orange saturates there, which Step 3's colour segmentation drops from the silhouette.
end_effector:
  object_rgba: [0.3, 0.15, 0.05, 1.0]
  object:
    kind: mesh
    mesh: pybullet_data://objects/mug.obj
    scale: 2.0
    xyz: [-0.09995, -0.00046, -0.00623]
    rpy_deg: [90.000, 0.020, 90.000]
contour_point:
  mode: image_point
  point_px: [319.0, 214.5]
  # a conic over the default 45 px arc fits the handle's outer curve to 0.51 px RMS (limit 0.6), 25 px to 0.09
  conic_half_arc_px: 25.0
