# Robustness family (issue 10): six lights in another layout (around the head and one low on
# the body side), centroid near but not at p.
end_effector:
  lights:
    - [0.12, -0.03, 0.17]
    - [-0.10, 0.05, 0.19]
    - [0.05, -0.13, 0.24]
    - [-0.13, -0.08, 0.10]
    - [0.07, 0.18, 0.12]
    - [0.0, -0.12, 0.03]
