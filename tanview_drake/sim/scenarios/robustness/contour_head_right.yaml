# Robustness family (issue 10): p on the head's right rim (image point snapped to the
# silhouette), its tangent steep in the image.
contour_point:
  mode: image_point
  point_px: [336.0, 246.0]
