# The project's own object: a doll-like figure (head, neck, body, arms, legs), a smooth implicit
# surface meshed by marching cubes when the scenario is first built (cached; no file needed).
# Its body and head are the default object's ellipsoids, so the default mount, start pose and
# lights fit it: the lights' centroid is the top of the head, p = (0, 0, 0.155), the default
# contour point (contour_point.mode head_top); the arms and legs hide none of them at the start.
end_effector:
  object:
    kind: doll
