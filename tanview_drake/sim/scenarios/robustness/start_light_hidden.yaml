# Robustness family (issue 10): a start pose (joint 6 at -20 deg) at which lights[3] is
# wholly behind the object: tracking starts with the other four and gives it a track when it
# shows during Step 2's sweep.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, -20.0]
