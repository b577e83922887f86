# Robustness family (issue 10): p on the head's right rim (image point snapped to the
# silhouette), 3 cm right of the head's axis. The start turns joint 6 to +40 deg so that the goal
# is in reach: from the default start the right rim's tangent is 84 deg from the rows and no goal
# lies within joint 5's limits. Here the tangent starts 37 deg from the rows and the goal (ground
# truth) is joint 5 at 78.1 deg, joint 6 at 78.2 deg: a 38 deg turn, like the default's.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, 40.0]
contour_point:
  mode: image_point
  point_px: [349.1, 223.2]
