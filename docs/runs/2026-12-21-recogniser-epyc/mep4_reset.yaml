# coord_ring_1M's first four teammates (the MEP finals mep-0..mep-3, in zoo order) with its learner
# settings and coord_ring_1M's recogniser (fresh after every teammate, 500 epochs, patience 100): 4M env steps a run (#21, 2026-12-22)
name: coord_ring_mep4
description: the first four teammates of coord_ring_1M, its learner settings (#21 diagnostics)
env: {family: overcooked, layout: coordination_ring, horizon: 400}
zoo: zoo/coordination_ring.h5
zoo_budget: default
teammates:
  - select: {kind: mep, checkpoint: final, count: 4}
steps_per_teammate: 1M
eval: {test_episodes: 32, recognition_episodes: 2, epsilon: 0.05}
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 3.0e-5, updates_per_batch: 4,
          lr_actor: 1.0e-3, critic_reset: true, lr_anneal: true, reg_step: separate, recognition_probe: random,
          entropy_form: uniform, oracle_critic: per_teammate,
          recogniser_epochs: 500, recogniser_patience: 100, recogniser_reset: true}
