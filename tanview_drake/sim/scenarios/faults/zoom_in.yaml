# Fault 1 (issue 14): the camcorder zooms in by 30 % mid-servo (the default run servos from
# about 5 s to 20 s). The controller is not told; the Broyden Jacobian adapts. Compare with the
# default scenario (the same run without the zoom): benchmarks/bench_faults.py.
faults:
  zoom: {t: 8.0, factor: 1.3, duration_s: 1.0}
