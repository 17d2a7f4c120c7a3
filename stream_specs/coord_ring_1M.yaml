# The paper's Coord. Ring stream at a budget this 2-core machine runs in an evening: the same 12
# teammates as coord_ring.yaml (the 8 MEP finals, then the 4 HSP finals, in zoo order), 1M env steps
# each instead of 5M, with the quick start's learner settings (quickstart.yaml explains each; the
# paper's Table 1 rates learn too slowly for 1M steps), except that every batch is learned from
# four times (updates_per_batch 4, not 2): on the first teammate alone that took P from 101.7 to
# 120.6 (3 seeds, docs/learners.md). One run is 12M env steps: about an hour on one thread of a
# 2-core AMD EPYC with two passes (2026-12-21, beside other work), about a third more with four.
# Oracle keeps one actor, told the teammate by a one-hot, but has a critic per teammate. An actor
# per teammate (as in the quick start) makes each batch twelve small actor updates instead of one:
# half the env steps per second here (measured side by side with other runs: 2.4k against 4.8k).
# Concord's embeddings share the hyper-network's rate here (no lr_embedding): the quick start's
# lr_embedding came after these runs; one seed of this stream with it (2026-12-24) averaged 103.6
# against 102.0, better on mep-5 and no better on the HSP teammates (docs/learners.md), so not yet.
# At test Concord plays the actor of the learned embedding nearest to the recognised one
# (recognition_output: nearest; the paper generates it from the recognised embedding itself): on
# this stream's first four teammates, 3 seeds, the same checkpoints averaged 127.0 that way and
# 91.8 the paper's way, where told the teammate (Concord (ID)) they average 126.8
# (docs/learners.md, "Recognition, not learning").
# The recogniser is trained afresh after every teammate, for up to 500 epochs with patience 100
# (recogniser_reset, recogniser_epochs, recogniser_patience; the defaults train the last teammate's
# recogniser further for at most 100 epochs, patience 20, which had not learned mep-3 in two seeds
# of three): on those checkpoints, recognised the paper's way, P_t(t) went from 108.0 to 126.4
# (told: 126.6), and on the whole stream's checkpoints recognition cost nothing (seed 0; docs/learners.md,
# "The recogniser: undertrained, ..."). It adds 20-30 minutes of recogniser training to a run here.
name: coord_ring_1M
description: >-
  Coord. Ring (random1), 8 MEP then 4 HSP teammates, 1M env steps each, with the quick start's
  learner settings. Its zoo, zoo/coordination_ring.h5, is kept in the repository (built on an AMD EPYC
  with `concordctl zoo build --layout coordination_ring --mep 8 --hsp 4 --budget default`;
  zoo/README.md).
env: {family: overcooked, layout: coordination_ring, horizon: 400}
zoo: zoo/coordination_ring.h5
zoo_budget: default     # the `zoo build --budget` its teammates come from (train warns about quick ones)
teammates:
  - select: {kind: mep, checkpoint: final, count: 8}
  - select: {kind: hsp, checkpoint: final, count: 4}
steps_per_teammate: 1M
eval: {test_episodes: 32, recognition_episodes: 2, epsilon: 0.05}
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 3.0e-5, updates_per_batch: 4,
          lr_actor: 1.0e-3, critic_reset: true, lr_anneal: true, reg_step: separate, recognition_probe: random,
          entropy_form: uniform, oracle_critic: per_teammate,
          recognition_output: nearest, recogniser_reset: true, recogniser_epochs: 500, recogniser_patience: 100}
