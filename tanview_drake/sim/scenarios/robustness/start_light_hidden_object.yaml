# Robustness family (issue 10): a start pose (joint 4 at 30 deg, joint 5 at 85, joint 6 at 35) at
# which lights[3] is wholly behind the object's head: tracking starts with the other four. Unlike
# start_light_hidden, whose light sits inside the forearm, a real arm can hold it: no light comes
# within 10 mm of the arm at the start, and the run records no light_arm_overlap.
initial_joints_deg: [0.0, 90.0, -90.0, 30.0, 85.0, 35.0]
