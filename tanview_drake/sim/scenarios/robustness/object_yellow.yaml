# Robustness family: a bright yellow object. The headlight drives its red and green to 255 over
# most of the object's image, so those pixels' chromaticity is not the object's; Step 3 reads them
# as the clipped copy of its colour (`contour._clipped_colour_dist2`). Before that the silhouette
# was the unclipped ring at the limb and the run stopped at Step 3 ("the contour is not smooth").
end_effector:
  object_rgba: [0.9, 0.75, 0.1, 1.0]
