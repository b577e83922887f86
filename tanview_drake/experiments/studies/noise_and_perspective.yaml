# Where the re-orientation strategy holds and where it breaks (issue 11): the accuracy experiment
# (paper §5, Figure 4(g)-(j)) swept over tracking noise, perspective and the start perturbation,
# for the paper's residual and the signed one. Projected camera: the lights' true projections plus
# Gaussian pixel noise (the rendered tracker's own error is about 0.05 px). Format: see
# tanview_drake/experiments/sweep.py. Run: tanview sweep noise_and_perspective --workers 2
scenario_file: ""            # the packaged default scenario (Figure 4(c)-(f) set-up)
experiment:
  camera_mode: projected
  noise_px: 0.05
  perturbation_deg: 45.0     # the paper's +-pi/4
# Camera distance at a fixed image size: fov_y follows the distance (sweep.py, derived-axis rule).
fixed_image_size: true
runs_per_cell: 8
seed: 0
grids:
  # Joint-space and tangent-plane error against tracking noise.
  - name: noise
    axes:
      - {field: noise_px, range: {start: 0.0, stop: 0.5, num: 6}}
      - {field: residual, values: [signed, paper]}
  # Against perspective: 2 m is strong perspective at this object size, 6 m nearly affine.
  - name: distance
    axes:
      - {field: camera.distance_m, range: {start: 2.0, stop: 6.0, num: 5}}
      - {field: residual, values: [signed, paper]}
  # Convergence rate and control updates against the start perturbation.
  - name: perturbation
    axes:
      - {field: perturbation_deg, values: [10.0, 20.0, 30.0, 45.0]}
      - {field: residual, values: [signed, paper]}
