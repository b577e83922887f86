# Robustness family (issue 10): twice the default's resolution (lights ~18 px in radius).
camera:
  width: 1280
  height: 960
