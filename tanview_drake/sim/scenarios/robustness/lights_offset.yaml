# Robustness family (issue 10): the default lights moved 4 cm as a rigid set, so their centroid
# is 4.1 cm off p (the affine camera is then linearised away from p).
end_effector:
  lights:
    - [0.13, 0.01, 0.135]
    - [-0.09, 0.09, 0.155]
    - [0.06, -0.11, 0.205]
    - [-0.10, -0.07, 0.075]
    - [0.10, 0.23, 0.105]
