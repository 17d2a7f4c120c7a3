# The paper's Many Orders stream (onion and tomato recipes).
name: many_orders
description: >-
  The paper's Many Orders stream: 8 MEP and 4 HSP teammates (final checkpoints), 7M env steps each
  (the public Concord code's budget for many_orders). Build the zoo with
  `concordctl zoo build --layout many_orders --mep 8 --hsp 4 --budget default`.
env: {family: overcooked, layout: many_orders, horizon: 400}
zoo: zoo/many_orders.h5
zoo_budget: default     # the `zoo build --budget` its teammates come from (train warns about quick ones)
teammates:
  - select: {kind: mep, checkpoint: final, count: 8}
  - select: {kind: hsp, checkpoint: final, count: 4}
steps_per_teammate: 7M
eval: {test_episodes: 32, recognition_episodes: 2}
