# Robustness family (issue 10): the camera rolled 3 deg about its ray, so the image columns are
# no longer along joint 4's projection (the paper's set-up assumes they are).
camera:
  roll_deg: 3.0
