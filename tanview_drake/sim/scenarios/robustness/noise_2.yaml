# Robustness family (issue 10): the default run with Gaussian intensity noise of 2 grey levels
# (0-255) on every colour channel of every frame, the tracker and Step 3 seeing the same frame.
image_noise_std: 2.0
seed: 1
