# Robustness family (issue 10): the camera at 6 m with a 5 deg field of view (same image size,
# nearly affine). The far clipping plane moves out with it.
camera:
  distance_m: 6.0
  fov_y_deg: 5.009
  far_m: 8.0
