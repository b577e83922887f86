# Robustness family (issue 10): a start pose at which about half of lights[3] is behind the
# object: its blob must be flagged (not whole), never tracked with a biased centroid.
initial_joints_deg: [0.0, 90.0, -90.0, -20.0, 70.0, -20.0]
