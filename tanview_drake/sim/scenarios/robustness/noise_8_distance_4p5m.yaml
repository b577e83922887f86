# Robustness family (issue 10): the camera at 4.5 m (fov narrowed to keep the object's image
# size, as distance_4p5m) with intensity noise of 8 grey levels: Step 3's tangent 0.27 deg off the
# true one (0.13 deg without noise) and the run 0.301 deg off T_p(S) (target 0.3 deg).
camera:
  distance_m: 4.5
  fov_y_deg: 6.676
image_noise_std: 8.0
seed: 17
