# Robustness family (issue 10): p is the smooth contour point whose tangent is closest to 60 deg
# from the image rows (the issue's measured case).
contour_point:
  mode: tangent_angle
  tangent_angle_deg: 60.0
