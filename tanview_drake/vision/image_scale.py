"""Pixel lengths that the scenario gives for a reference image height (480 rows) scale with the
image, so that resolution changes nothing but the information available: one definition of that
scale for every measurement.

Step 3's contour windows also follow the object's own image size (issue 10, item 4): at another
distance with the same field of view the silhouette shrinks or grows, and an arc of fixed pixel
length would cover another part of the contour. They are given for an object of
`REFERENCE_OBJECT_PX` at 480 rows (the square root of the silhouette's area: the default
object at the default distance, the size at which the scenario's lengths were chosen) and scaled
by the silhouette measured in each image (`object_scale`)."""

from __future__ import annotations

import math

REFERENCE_ROWS = 480
REFERENCE_OBJECT_PX = 127.0

__all__ = ["REFERENCE_OBJECT_PX", "REFERENCE_ROWS", "object_scale", "pixel_scale"]


def pixel_scale(height: float) -> float:
    """The factor from a length given at `REFERENCE_ROWS` image rows to the same length at `height` rows."""
    return float(height) / REFERENCE_ROWS


def object_scale(silhouette_area_px: float, reference_object_px: float) -> float:
    """The factor from a length given for an object of image size `reference_object_px` (square
    root of its silhouette's area) to the same length on a silhouette of `silhouette_area_px`
    pixels; 1 when no reference is given (<= 0) or the silhouette is empty."""
    if reference_object_px <= 0 or silhouette_area_px <= 0:
        return 1.0
    return math.sqrt(float(silhouette_area_px)) / float(reference_object_px)
