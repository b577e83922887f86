# Every key, its meaning, unit, allowed values and default: docs/scenario.md, or
# `tanview scenario --describe`. A scenario file of your own overrides these keys one by one;
# `tanview scenario --show F` prints what F resolves to.
#
# Default scenario: the paper's Figure 4(c)-(f) run. The camera is aligned at the nominal pose
# (joint 4 along the image columns, joint 6 on the optical ray: a 90 deg bend of joint 5). The run
# starts with joint 5 at 75 deg, so joint 6 is 15 deg off the optical ray, and the object is
# mounted so that at the start the top of its head is on the rim with T_p(S) crossing the image
# along a line 35 deg from the rows (the rod shows it). Reaching the goal then needs joint 6
# (about +36 deg) and joint 5 (about +2.8 deg).
seed: 0
nominal_joints_deg: [0.0, 90.0, -90.0, 0.0, 90.0, 0.0]
initial_joints_deg: [0.0, 90.0, -90.0, 0.0, 75.0, 0.0]
camera:
  distance_m: 3.0
  width: 640
  height: 480
  fov_y_deg: 10.0
  fps: 30.0
end_effector:
  body_semi_axes: [0.05, 0.04, 0.08]
  head_semi_axes: [0.045, 0.035, 0.04]
  head_center_z: 0.115
  # Lights: object frame (origin body centre, +z to the head, -y towards the camera at the start).
  # Their centroid is the top of the head p = (0, 0, 0.155): the affine camera fitted to them is
  # then the perspective camera linearised at p, which keeps weak perspective's first-order bias
  # off T_p(S). Their spread in depth (-0.14 to +0.20) conditions the affine frame's third axis.
  lights:
    - [0.11, -0.02, 0.155]
    - [-0.11, 0.06, 0.175]
    - [0.04, -0.14, 0.225]
    - [-0.12, -0.10, 0.095]
    - [0.08, 0.20, 0.125]
  light_radius: 0.01
  # Pose of O in the flange frame, chosen so that the top of the head is on the rim at the start.
  mount_xyz: [-0.12234, 0.08891, 0.06605]
  mount_rpy_deg: [77.1924, -8.8234, 55.9912]
strategy:
  sweep_amplitude_deg: 20.0
contour_point:
  mode: head_top
controller:
  period_s: 1.0
  residual: signed
image_noise_std: 0.0  # grey levels (0-255 scale)
