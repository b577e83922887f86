# The project's doll (doll.yaml), p on the side of its head: the smooth contour point whose
# tangent is nearest -30 deg (the head top's is +35 deg). Step 8 restores the view at joint 4 =
# +7.9 deg (the old sweep reported "no Procrustes minimum inside the joint-4 range" here).
end_effector:
  object:
    kind: doll
contour_point:
  mode: tangent_angle
  tangent_angle_deg: -30.0
