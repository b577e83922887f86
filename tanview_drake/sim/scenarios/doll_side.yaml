# The project's doll (doll.yaml), p on the side of its head: the smooth contour point whose
# tangent is nearest -30 deg (the head top's is +35 deg). Joint 4 then ends about 40 deg from its
# value at convergence, where a fixed +/-40 deg Step-8 sweep used to find no minimum.
end_effector:
  object:
    kind: doll
contour_point:
  mode: tangent_angle
  tangent_angle_deg: -30.0
