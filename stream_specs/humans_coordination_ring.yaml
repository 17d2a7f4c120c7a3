# A stream of real people (the paper's 4.3, on the public 2019 data): four proxy sets of the
# coordination_ring players, each a BC proxy of a group of alike train-split workers, met one after another.
name: humans_coordination_ring
description: >-
  Four behaviour-cloned proxies of groups of the 2019 human players of coordination_ring (train split,
  workers pooled by their share of pauses; concordctl.zoo.bc.worker_groups), played with Carroll
  et al.'s play-time rules, 1M env steps each; evaluated also with the held-out h-proxy (the test
  split's players). Build the zoo with
  `concordctl zoo build --layout coordination_ring --bc-human --bc-groups 4 --budget default --out zoo/coordination_ring_humans.h5`.
env: {family: overcooked, layout: coordination_ring, horizon: 400}
# A zoo file of its own: zoo/coordination_ring.h5 is the reference zoo kept in the repository (zoo/README.md),
# and building the proxies into it would change that file.
zoo: zoo/coordination_ring_humans.h5
teammates:
  - {id: coordination_ring/bc-g0/final, label: humans-0}
  - {id: coordination_ring/bc-g1/final, label: humans-1}
  - {id: coordination_ring/bc-g2/final, label: humans-2}
  - {id: coordination_ring/bc-g3/final, label: humans-3}
steps_per_teammate: 1M
eval: {test_episodes: 32, recognition_episodes: 2, extra: [human]}
# The quick start's learner settings (stream_specs/quickstart.yaml explains each one), with two
# changes for 1M env steps a teammate, both measured on humans_cramped_room's first teammate (3 seeds,
# docs/learners.md, "The human proxies' first teammate"): every batch learned from four times
# (updates_per_batch 4, as coord_ring_1M), and Concord's generated weights stepped as a plain actor's
# (hyper_step actor; the paper's one Adam: --set hyper_step=adam). P_1(1) went from 27.7 to 145.2 for
# Concord and from 72.5 to 139.2 for Vanilla. The 2026-12-24 grid in docs/results.md ran before them
# (updates_per_batch 2, hyper_step adam).
# The recogniser as coord_ring_1M's (trained afresh after every teammate, up to 500 epochs, patience 100;
# at test the actor of the learned embedding nearest to the recognised one): the second 2026-12-24
# grid's Concord runs, 3 seeds, recognised from the quick start's recogniser named the right proxy set in
# 0.52-0.65 of trials after four and averaged 66.0; the same checkpoints with the recogniser retrained
# this way named it in 0.90-0.95 and averaged 122.5 (told the teammate: 122.3; docs/learners.md,
# "Recognising the human proxies"). The paper's output: --set recognition_output=embedding.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 3.0e-5, lr_embedding: 1.0e-3,
          updates_per_batch: 4, hyper_step: actor,
          lr_actor: 1.0e-3, critic_reset: true, lr_anneal: true, reg_step: separate, recognition_probe: random,
          entropy_form: uniform, oracle_actor: per_teammate, oracle_critic: per_teammate,
          recognition_output: nearest, recogniser_reset: true, recogniser_epochs: 500, recogniser_patience: 100}
