"""Pixel lengths that the scenario gives for a reference image height (480 rows) scale with the
image, so that resolution changes nothing but the information available: one definition of that
scale for every measurement."""

REFERENCE_ROWS = 480

__all__ = ["REFERENCE_ROWS", "pixel_scale"]


def pixel_scale(height: float) -> float:
    """The factor from a length given at `REFERENCE_ROWS` image rows to the same length at `height` rows."""
    return float(height) / REFERENCE_ROWS
