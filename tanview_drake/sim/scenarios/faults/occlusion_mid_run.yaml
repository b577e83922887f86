# Issue 14, fault 3: an occluder passes in front of lights[1] for 2 s during Steps 4-7 (the
# servo runs from about 4 s to 16 s on the default scenario). The tracker shows the light as
# predicted by the affine frame (Eq. 1 from the other four), the estimator and the controller go
# on with the four it measures, and the light keeps its identity when it reappears.
faults:
  occlusion:
    t_start_s: 7.0
    duration_s: 2.0
    lights: [1]
