# The paper's Open Asy. Advantages stream (unident_open).
name: open_asymmetric_advantages
description: >-
  The paper's Open Asy. Advantages stream (unident_open): 8 MEP and 4 HSP teammates (final
  checkpoints), 7M env steps each (the public Concord code's budget for unident_open). Build the zoo
  with `concordctl zoo build --layout open_asymmetric_advantages --mep 8 --hsp 4 --budget default`.
env: {family: overcooked, layout: open_asymmetric_advantages, horizon: 400}
zoo: zoo/open_asymmetric_advantages.h5
zoo_budget: default     # the `zoo build --budget` its teammates come from (train warns about quick ones)
teammates:
  - select: {kind: mep, checkpoint: final, count: 8}
  - select: {kind: hsp, checkpoint: final, count: 4}
steps_per_teammate: 7M
eval: {test_episodes: 32, recognition_episodes: 2}
