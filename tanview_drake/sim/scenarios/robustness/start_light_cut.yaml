# Robustness family (issue 10): a start pose at which about half of lights[3] is hidden: its blob
# must be flagged (not whole), never tracked with a biased centroid. What hides it is the forearm,
# which the light sits 18 mm inside at the start (a collision no real arm makes: the scenario
# warning and the run's light_arm_overlap say so); start_light_cut_object has the object cut it.
initial_joints_deg: [0.0, 90.0, -90.0, -20.0, 70.0, -20.0]
