# Robustness family (issue 10): intensity noise of 8 grey levels on every frame, the most the
# issue asks Step 1 and Step 3 to stay accurate under (target: tangent-plane error <= 0.3 deg).
image_noise_std: 8.0
seed: 3
