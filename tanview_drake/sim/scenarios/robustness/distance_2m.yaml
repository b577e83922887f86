# Robustness family (issue 10): the camera at 2 m, its field of view widened so that the object
# keeps its image size: tan(fov/2) = tan(5 deg) * 3 / 2 (more perspective than the default).
camera:
  distance_m: 2.0
  fov_y_deg: 14.95
