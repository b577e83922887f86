# Fault 2 (issue 14): the camera is knocked mid-servo and turns 3 deg about its optical ray. The
# goal becomes T_p(S) projecting to a row of the turned camera; the ground truth is taken there.
faults:
  camera_bump: {t: 8.0, roll_deg: 3.0}
