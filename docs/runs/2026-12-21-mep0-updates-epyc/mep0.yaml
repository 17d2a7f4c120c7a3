name: diag_mep0
description: one MEP final of the Coord. Ring zoo alone, coord_ring_1M's learner settings (#21 diagnostics)
env: {family: overcooked, layout: coordination_ring, horizon: 400}
zoo: zoo/coordination_ring.h5
teammates:
  - {id: coordination_ring/mep-0/final}
steps_per_teammate: 1M
eval: {test_episodes: 32, recognition_episodes: 2, epsilon: 0.05}
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 3.0e-5, updates_per_batch: 2,
          lr_actor: 1.0e-3, critic_reset: true, lr_anneal: true, reg_step: separate, recognition_probe: random,
          entropy_form: uniform, oracle_critic: per_teammate}
