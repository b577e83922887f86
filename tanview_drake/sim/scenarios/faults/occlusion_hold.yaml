# Issue 14, fault 3 below four lights: an occluder hides lights[1] and lights[3] for 2.5 s during
# Steps 4-7. With three lights Π(t) is undefined: the controller holds still (it makes no
# Broyden update and does not count the periods) and resumes when the lights return.
faults:
  occlusion:
    t_start_s: 7.0
    duration_s: 2.5
    lights: [1, 3]
