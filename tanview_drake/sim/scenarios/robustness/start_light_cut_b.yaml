# Robustness family (issue 10): a start pose at which about a third of lights[2] is covered.
initial_joints_deg: [0.0, 90.0, -90.0, 20.0, 70.0, 0.0]
