# Fault 5 (issue 14): as joint_limit_other_solution.yaml (the nearer zero past joint 5's limit),
# told not to look for the other solution: the run ends failed, "goal beyond joint 5's limit",
# exit 1, without ever commanding past the limit, back at the best pose it reached.
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 97.0, 50.0]
camera:
  roll_deg: 60.0
controller:
  at_joint_limit: fail
