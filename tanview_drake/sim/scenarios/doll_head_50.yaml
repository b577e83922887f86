# The project's doll (doll.yaml), p on the upper right of its head: the smooth contour point whose
# tangent is nearest +50 deg (the head top's is +35 deg).
end_effector:
  object:
    kind: doll
contour_point:
  mode: tangent_angle
  tangent_angle_deg: 50.0
