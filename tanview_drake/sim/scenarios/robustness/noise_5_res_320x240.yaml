# Robustness family (issue 10): 320x240 (lights ~4.5 px in radius) with intensity noise of 5
# grey levels: the worst valid light over the run was 0.246 px from its true projection (target
# 0.2 px; 0.196 px without noise, 0.222 px at 8 grey levels with another draw).
camera:
  width: 320
  height: 240
image_noise_std: 5.0
seed: 16
