# Robustness family (issue 10): p on the body's left rim, below its middle (the head is not in
# the contour arc). The start turns joint 6 to -40 deg so that the goal is in reach: from the
# default start this point's tangent is 77 deg from the rows and its goal needs a 78 deg turn of
# joint 6 (past the +/-45 deg the accuracy experiment validates; the controller ran into joint
# 5's limit). Here the tangent starts 35 deg from the rows and the goal (ground truth) is joint 5
# at 77.8 deg, joint 6 at -76.1 deg: a 36 deg turn, like the default's.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, -40.0]
contour_point:
  mode: image_point
  point_px: [137.5, 225.9]
