# Robustness family (issue 10): the camera at 4.5 m, fov narrowed to keep the object's image
# size: tan(fov/2) = tan(5 deg) * 3 / 4.5.
camera:
  distance_m: 4.5
  fov_y_deg: 6.676
