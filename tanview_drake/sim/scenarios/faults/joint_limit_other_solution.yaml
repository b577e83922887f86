# Fault 5 (issue 14): a start whose nearer zero of C lies past joint 5's limit. With the camera
# aligned at joint 5 = 90 deg, its rows along joint 5's axis, the two zeros (Figure 3) lie at
# 90 -/+ d deg with d no larger than the start's own distance from 90 deg: no start inside the
# limits has one past them. A camera rolled 60 deg about its ray breaks that: from joints 5, 6 =
# 97, 50 deg the nearer zero is at about 103.7, -26 deg, past joint 5's 100 deg, the other one at
# about 76.3, 154 deg (and the lights stay 2.5 radii apart through the Step-2 sweep). The
# controller never commands past the limit: held there, it turns joint 6 half a turn and servos
# to the other solution (controller.at_joint_limit).
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 97.0, 50.0]
camera:
  roll_deg: 60.0
controller:
  at_joint_limit: other_solution
