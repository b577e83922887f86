# Robustness family (issue 10): 1.5 times the default's resolution.
camera:
  width: 960
  height: 720
