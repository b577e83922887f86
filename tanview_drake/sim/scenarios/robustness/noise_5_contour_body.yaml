# Robustness family (issue 10): contour_body's point and start pose with intensity noise of 5
# grey levels. p is 19 cm from the lights' centroid, so Steps 4-7 first stop 1 deg off and the
# later rounds of Steps 4-8 carry the correction, each from the last round's Jacobian: with noise
# its Broyden secants on the rounds' sub-0.1 deg steps drifted until the converged update
# commanded 0.75 deg from |y| = 0.0016, C was 0.02 after Step 8 and the run ended 0.63 deg off
# T_p(S) (0.24 deg at 8 grey levels, another draw). Now a converged step more than four times
# the one before it is refused (SupervisorParams.converged_step_growth): 0.102 deg in 22 updates.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, -40.0]
contour_point:
  mode: image_point
  point_px: [137.5, 225.9]
image_noise_std: 5.0
seed: 15
