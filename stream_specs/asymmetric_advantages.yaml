# The paper's Asy. Advantages stream: the 6-row, 3-pot unident_s8 grid (asymmetric_advantages_s8),
# not overcooked-ai's 5-row asymmetric_advantages.
name: asymmetric_advantages
description: >-
  The paper's Asy. Advantages stream (unident_s8): 8 MEP and 4 HSP teammates (final checkpoints),
  10M env steps each (the public Concord code's budget for unident_s8). Build the zoo with
  `concordctl zoo build --layout asymmetric_advantages_s8 --mep 8 --hsp 4 --budget default`.
env: {family: overcooked, layout: asymmetric_advantages_s8, horizon: 400}
zoo: zoo/asymmetric_advantages_s8.h5
zoo_budget: default     # the `zoo build --budget` its teammates come from (train warns about quick ones)
teammates:
  - select: {kind: mep, checkpoint: final, count: 8}
  - select: {kind: hsp, checkpoint: final, count: 4}
steps_per_teammate: 10M
eval: {test_episodes: 32, recognition_episodes: 2}
