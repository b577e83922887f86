# Robustness family (issue 10): intensity noise of 5 grey levels on every frame.
image_noise_std: 5.0
seed: 2
