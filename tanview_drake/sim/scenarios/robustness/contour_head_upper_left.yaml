# Robustness family (issue 10): p on the head's upper-left rim, tangent at about -45 deg.
contour_point:
  mode: image_point
  point_px: [265.0, 221.0]
