# Robustness family (issue 10): p on the body's left rim rather than the head.
contour_point:
  mode: image_point
  point_px: [181.0, 345.0]
