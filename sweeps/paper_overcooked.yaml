# The paper's Overcooked grid (Tables 3 and 4): 4 layouts x 6 learners x 5 seeds = 120 runs.
# Each stream keeps its own budget (coord_ring 5M env steps a teammate, asymmetric_advantages 10M,
# many_orders and open_asymmetric_advantages 7M: the public code's); set steps_per_teammate to
# give them all one budget.  The zoos must exist first (docs/sweeps.md says how to build them).
#   concordctl sweep sweeps/paper_overcooked.yaml --backend ray --address auto
name: paper_overcooked
description: Concord against EWC, CLEAR, Vanilla DOP and Oracle on the four Overcooked layouts
streams:
  - coord_ring
  - asymmetric_advantages
  - many_orders
  - open_asymmetric_advantages
learners:
  - concord
  - concord-id
  - oracle
  - ewc
  - clear
  - vanilla
seeds: [0, 1, 2, 3, 4]
report:
  out: results/paper_overcooked-report
  reference: concord
