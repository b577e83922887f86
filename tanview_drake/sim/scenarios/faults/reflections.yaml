# Issue 14, fault 4: a specular reflection next to one light in a fifth of the frames, and one
# light's blob displaced by 1.5 light radii (mis-tracked) in one frame in twenty, from the start.
# No identity may swap, and the estimator rejects the displaced lights by the residual of the
# affine fit before they reach Π(t), the control vector and the Broyden update.
faults:
  reflection:
    fraction: 0.2
    distance_radii: 3.0
    misplace_fraction: 0.05
    misplace_radii: 1.5
