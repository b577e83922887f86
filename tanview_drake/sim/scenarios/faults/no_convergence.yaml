# Fault 6 (issue 14): the update budget is used up before the servo converges (5 updates: the
# probes take three). The run ends failed with the reason and the best pose reached (lowest |y|),
# where the arm returns; every output is written; exit 1.
controller:
  max_updates: 5
