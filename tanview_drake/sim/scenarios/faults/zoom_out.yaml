# Fault 1 (issue 14): the camcorder zooms out by 30 % mid-servo. Compare with the default
# scenario: benchmarks/bench_faults.py.
faults:
  zoom: {t: 8.0, factor: 0.7, duration_s: 1.0}
