# The project's doll (doll.yaml), p on the side of its head: the smooth contour point whose
# tangent is nearest -30 deg (the head top's is +35 deg). Step 8 restores the view at joint 4 =
# +8.1 deg. Step 3's tangent is 0.10 deg from the true one, but Steps 4-7 stop 0.85 deg from the
# affine model's goal (error budget) and the run ends 1.0 deg from the true tangent plane (README,
# mesh objects: a point that misses; doll_head_right is the third doll point).
end_effector:
  object:
    kind: doll
contour_point:
  mode: tangent_angle
  tangent_angle_deg: -30.0
