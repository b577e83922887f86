# Robustness family (issue 10): p is the smooth contour point whose tangent is closest to -60 deg
# from the image rows: the head's upper-left rim, 40 px of arc above the neck where the head meets
# the body. A conic over Step 3's full 45 px arc reaches the neck and tilts the tangent by 0.8 deg
# (`tanview explore --tangent-angle -60` re-oriented 0.725 deg off); it must stop short of it.
contour_point:
  mode: tangent_angle
  tangent_angle_deg: -60.0
