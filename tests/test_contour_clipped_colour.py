"""Step 3's silhouette of a bright object whose headlit middle clips at 255 (a researcher's yellow
object: red and green saturate, so those pixels' chromaticity leaves the object's): the clipped
pixels are still the object's (`contour.silhouette_mask`), and pixels that no brightness of the
object's colour explains are not."""

import numpy as np

from tanview_drake.vision import contour

YELLOW = (0.9, 0.75, 0.1)


def _headlit_disc(rgb, peak: float, radius: float = 40.0, size: int = 128) -> np.ndarray:
    """A Lambertian sphere lit from the camera: brightness peak * cos(angle), clipped to 8 bits."""
    yy, xx = np.mgrid[0:size, 0:size]
    d2 = ((xx - size / 2) ** 2 + (yy - size / 2) ** 2) / radius**2
    shade = np.sqrt(np.clip(1.0 - d2, 0.0, None))
    img = np.zeros((size, size, 4), np.uint8)
    img[..., :3] = np.clip(np.round(peak * shade[..., None] * np.asarray(rgb)), 0, 255).astype(np.uint8)
    img[..., 3] = 255
    return img


def test_a_clipped_middle_stays_in_the_silhouette():
    img = _headlit_disc(YELLOW, peak=900.0)
    assert (img[..., 0] == 255).mean() > 0.2  # most of the disc has its red clipped
    mask = contour.silhouette_mask(img, YELLOW) > 0
    lit = img[..., :3].max(axis=-1) >= 8
    # the whole lit disc, not the unclipped ring around it
    assert abs(int(mask.sum()) - int(lit.sum())) < 0.02 * lit.sum()
    assert mask[64, 64]


def test_an_unclipped_object_is_segmented_as_before():
    img = _headlit_disc(YELLOW, peak=250.0)
    assert img[..., :3].max() < 254
    mask = contour.silhouette_mask(img, YELLOW) > 0
    lit = img[..., :3].max(axis=-1) >= 8
    assert abs(int(mask.sum()) - int(lit.sum())) < 0.02 * lit.sum()


def test_a_clipped_pixel_of_another_colour_is_not_the_object():
    img = _headlit_disc(YELLOW, peak=900.0)
    # a saturated blue patch: its unclipped red and green are no scaled copy of the yellow
    img[10:20, 10:20, :3] = (40, 60, 255)
    # red clipped but the green far too dark for the yellow at that brightness
    img[10:20, 100:110, :3] = (255, 30, 20)
    mask = contour.silhouette_mask(img, YELLOW, open_px=0, fill_holes=False) > 0
    assert not mask[10:20, 10:20].any() and not mask[10:20, 100:110].any()


def test_a_pure_colour_clipped_in_its_one_channel_is_the_object():
    """A pure red's clipped middle has no other channel to tell its brightness: the clip does."""
    red = (1.0, 0.0, 0.0)
    img = _headlit_disc(red, peak=900.0)
    mask = contour.silhouette_mask(img, red) > 0
    lit = img[..., :3].max(axis=-1) >= 8
    assert abs(int(mask.sum()) - int(lit.sum())) < 0.02 * lit.sum()
