# Robustness family (issue 10): a start pose (joint 4 at 30 deg, joint 5 at 80, joint 6 at 25) at
# which about half of lights[3] is behind the object's head: its blob must be flagged (not whole),
# never tracked with a biased centroid. Unlike start_light_cut, whose light sits inside the
# forearm, a real arm can hold it: no light comes within 10 mm of the arm at the start, and the
# run records no light_arm_overlap.
initial_joints_deg: [0.0, 90.0, -90.0, 30.0, 80.0, 25.0]
