# The quick start's stream: two scripted teammates on cramped_room whose best responses conflict.
# The feeder (script-onion) only puts onions in the pot, so the agent must serve; the server
# (script-dish) only serves, so the agent must bring the onions. An agent that learns to feed for
# the server has unlearned serving for the feeder, unless it keeps a policy per teammate.
name: quickstart
description: >-
  Quick-start stream on cramped_room: the scripted feeder, then the scripted server, 2M env steps
  each. Build the zoo with `concordctl zoo build --layout cramped_room --scripted`.
env: {family: overcooked, layout: cramped_room, horizon: 400}
zoo: zoo/cramped_room.h5
teammates:
  - cramped_room/script-onion
  - cramped_room/script-dish
steps_per_teammate: 2M
# The agents are evaluated as they act at the end of training, with 5% random actions (the
# learners' final exploration). Without them the nearly deterministic policies often block the
# scripted partner in the narrow kitchen for the rest of the game: Vanilla seed 2 delivered 33 a
# game with the feeder, against 187 in its last training batches.
eval: {test_episodes: 32, recognition_episodes: 2, epsilon: 0.05}
# Settings for a budget of minutes (docs/learners.md has the measurements):
# - the paper's Table 1 critic rate (1e-4) and DOP's TD(lambda) of 0.8 learn too slowly, so the
#   critic's rate is 1e-3 and lambda 0.95, and exploration ends within 200k steps of each teammate;
# - every batch is learned from twice, the actor's rate doubled (1e-3): the agent starts to deliver
#   after about 500k steps instead of 1.1M;
# - a fresh critic for the second teammate: with the first teammate's values the agent's policy
#   stayed a deterministic server and never found the onions in 1M steps;
# - the hyper-network's Adam rate is 3e-5 (Table 1: 1e-3). A generated actor weight is the sum of
#   about 20 hyper-network weights times their inputs, so one Adam step moves it some 20 times as
#   far as a step on a plain actor weight. At 2e-4 and at 1e-4 Concord's return rose and then fell
#   to 0 for good, within the first or the second teammate, depending on the seed (and with
#   lr_anneal at 1e-4, one seed of two never learned the feeder);
# - the embeddings have their own rate, 1e-3 (lr_embedding): the new teammate's embedding is the one
#   part the regulariser does not hold back, and at 3e-5 it moved 0.09 in 2M steps. With 1e-3 the
#   server's P rose from 86 to 120 (seed 0, same machine); over 3 seeds the average was 132 +- 13;
# - every optimiser's rate decays linearly to 0 over each teammate (lr_anneal): now and then a
#   single update halved the return, and when it was a teammate's last one the checkpoint kept the
#   damage (Vanilla seed 2 delivered 63 with the feeder after training at 187).
# - Concord's regulariser takes its own Adam step after the actor's (reg_step: separate). In one
#   joint step its gradients, far larger than the new teammate's actor gradients, filled Adam's
#   statistics, and the second teammate was never learned (return 0 in 2M steps; separate: 126);
# - the recogniser reads episodes played with random actions, in its buffer and at test
#   (recognition_probe: random). Probed with the mean embedding's actor, episodes with the feeder
#   looked like none the recogniser had seen, and the agent played the server's role with it (0;
#   random probe: 178);
# - Oracle has an actor and a critic of its own for every teammate (oracle_actor, oracle_critic:
#   per_teammate; the other learners ignore both). With one actor told the teammate by a one-hot,
#   and one critic (told it too or not), Oracle served for the feeder and never fed the server
#   (0-3 in 3 seeds); with an actor each and one critic the server's actor still hardly learned
#   (18-111 at 4M steps): the critic's statistics were the feeder's. With a critic each it learns both;
# - the entropy bonus is minus the uniform distribution's cross-entropy to the policy
#   (entropy_form: uniform). With the entropy itself, Vanilla's policy dropped two actions (down
#   and interact) early at the server, for good, as the entropy's gradient vanishes with their
#   probability, and it never delivered (3 of 3 seeds; uniform: 126 at 1.5M steps).
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 3.0e-5, lr_embedding: 1.0e-3,
          updates_per_batch: 2,
          lr_actor: 1.0e-3, critic_reset: true, lr_anneal: true, reg_step: separate, recognition_probe: random,
          entropy_form: uniform, oracle_actor: per_teammate, oracle_critic: per_teammate}
