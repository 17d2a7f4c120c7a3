# SMAC-like 2s1z (paper sec. 4.2; App. C.1 and Table 2 write 2z1s): 2 stalkers and 1 zealot a side.
# The AI agents hold the stalkers, one human-like teammate the zealot. Build the teammates with
# `concordctl zoo build-combat --map 2s1z` (the paper's own definition, 1 stalker and 2 zealots, is
# the map 2z1s: copy this file and change the map and ids).
name: 2s1z
description: >-
  2s1z with a single teammate (the zealot) met in turn as poor, medium and expert, 1.5M env steps
  each (paper Table 2).
env: {family: combat, layout: 2s1z, horizon: 120}
zoo: zoo/combat.h5
teammates:
  - {id: 2s1z/dop-0/poor, label: P}
  - {id: 2s1z/dop-0/medium, label: M}
  - {id: 2s1z/dop-0/expert, label: E}
steps_per_teammate: 1.5M
eval: {test_episodes: 64, recognition_episodes: 2}
# The critic settings are the quick start's (docs/learners.md); a BPTT piece covers a whole battle.
# The reward keeps the default scale of 0.1 (at most 2 per battle): unscaled, the actor's
# advantages dwarf the entropy bonus and its policy turned deterministic within the first pair
# (docs/combat.md). Concord's hyper-network takes the quick start's Adam rate (2e-4): at Table 1's
# 1e-3 its generated actor turned deterministic within the first pair on 4m.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 2.0e-4, actor_chunk: 120}
