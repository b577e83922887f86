# Robustness family (issue 10): a start pose (joint 6 at -20 deg) at which lights[3] is wholly
# hidden: tracking starts with the other four and gives it a track when it shows during Step 2's
# sweep. What hides it is the forearm, which the light sits 20 mm inside at the start (a collision
# no real arm makes: the scenario warning and the run's light_arm_overlap say so);
# start_light_hidden_object has the object hide it.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, -20.0]
