# Robustness family (issue 10): another start pose (joint 4 at 10 deg, joint 6 at -20 deg)
# with lights[3] wholly hidden at the start, inside the forearm (20 mm in: a collision no real arm
# makes, which the scenario warning and the run's light_arm_overlap say).
initial_joints_deg: [0.0, 90.0, -90.0, 10.0, 75.0, -20.0]
