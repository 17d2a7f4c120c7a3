# SMAC-like 4m (paper sec. 4.2, Fig. 4b): 4 marines a side; the AI agents hold marines 0 and 1, a
# pair of human-like teammates marines 2 and 3 (the first id plays marine 2). The pairs combine one
# DOP team's poor (P), medium (M) and expert (E) snapshots. Build them with
# `concordctl zoo build-combat --map 4m`.
name: 4m
description: >-
  4m with pairs of teammates P&P, P&E, M&M, E&E, 2M env steps each (the paper's Table 2 figure for
  4m is unreadable in our copy).
env: {family: combat, layout: 4m, horizon: 60}
zoo: zoo/combat.h5
teammates:
  - {ids: [4m/dop-0/poor, 4m/dop-0/poor], label: P&P}
  - {ids: [4m/dop-0/poor, 4m/dop-0/expert], label: P&E}
  - {ids: [4m/dop-0/medium, 4m/dop-0/medium], label: M&M}
  - {ids: [4m/dop-0/expert, 4m/dop-0/expert], label: E&E}
steps_per_teammate: 2M
eval: {test_episodes: 64, recognition_episodes: 2}
# The critic settings are the quick start's (docs/learners.md); a BPTT piece covers a whole battle.
# The reward keeps the default scale of 0.1 (at most 2 per battle): unscaled, the actor's
# advantages dwarf the entropy bonus and its policy turned deterministic within the first pair
# (docs/combat.md). Concord's hyper-network takes the quick start's Adam rate (2e-4): at Table 1's
# 1e-3 its generated actor turned deterministic within the first pair on 4m.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 2.0e-4, actor_chunk: 60}
