# SMAC-like 3m (paper sec. 4.2, App. D.5): 3 marines a side; the AI agents hold marines 0 and 1, one
# human-like teammate holds marine 2. The teammates are one DOP team's poor, medium and expert
# snapshots: build them with `concordctl zoo build-combat --map 3m`.
name: 3m
description: >-
  3m with a single teammate met in turn as poor, medium and expert (DOP snapshots), 3M env steps
  each (paper Table 2).
env: {family: combat, layout: 3m, horizon: 60}
zoo: zoo/combat.h5
teammates:
  - {id: 3m/dop-0/poor, label: P}
  - {id: 3m/dop-0/medium, label: M}
  - {id: 3m/dop-0/expert, label: E}
steps_per_teammate: 3M
eval: {test_episodes: 64, recognition_episodes: 2}
# The critic settings are the quick start's (docs/learners.md); a BPTT piece covers a whole battle.
# The reward keeps the default scale of 0.1 (at most 2 per battle): unscaled, the actor's
# advantages dwarf the entropy bonus and its policy turned deterministic within the first pair
# (docs/combat.md). Concord's hyper-network takes the quick start's Adam rate (2e-4): at Table 1's
# 1e-3 its generated actor turned deterministic within the first pair on 4m.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 2.0e-4, actor_chunk: 60}
