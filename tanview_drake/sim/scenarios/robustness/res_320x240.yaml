# Robustness family (issue 10): a quarter of the default's pixels. The lights are ~4.5 px in
# radius; every gate and window follows from the image, so only the information changes.
camera:
  width: 320
  height: 240
