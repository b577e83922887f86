# Robustness family (issue 10): start_light_hidden's start pose (lights[3] inside the forearm, the
# arm's wrist behind the head top) with intensity noise of 5 grey levels. The limb pixels that blend
# the object with the grey arm sit at the edge of Step 3's colour test, and the noise left in its
# frame average flips some of them: Step 3's tangent 0.14 +- 0.04 deg off over six noise draws
# (0.09 on the clean frame). Under VTK at wt-acc bd3e075 this run missed its target (0.231 deg).
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, -20.0]
image_noise_std: 5.0
seed: 2
