# Fault 2 (issue 14): the camera is knocked mid-servo and moves 2 cm sideways and 1 cm down
# (about 18 px and 9 px at 3 m). The goal becomes T_p(S) projecting to a row of the moved camera.
faults:
  camera_bump: {t: 8.0, shift_m: [0.02, 0.01, 0.0]}
