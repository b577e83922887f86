# The project's doll (doll.yaml), p on the right side of its head, above the neck (tangent -73 deg
# at the start; the head top's is +35 deg): smooth and convex over Step 3's arc, clear of the neck
# and of the lights. Step 8 restores the view at joint 4 = +14 deg.
end_effector:
  object:
    kind: doll
contour_point:
  mode: image_point
  point_px: [336.5, 260.3]
