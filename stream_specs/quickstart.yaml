# The quick start's stream: three scripted teammates on cramped_room whose best responses conflict.
# A feeder (script-onion) needs a partner who serves; a server (script-dish) needs one who brings
# onions; script-all does both. An agent that learns to feed for the server has unlearned serving
# for the feeder, unless it keeps a policy per teammate.
name: quickstart
description: >-
  Quick-start stream on cramped_room: the scripted feeder, server and all-rounder, 1M env steps
  each. Build the zoo with `concordctl zoo build --layout cramped_room --scripted`.
env: {family: overcooked, layout: cramped_room, horizon: 400}
zoo: zoo/cramped_room.h5
teammates:
  - cramped_room/script-onion
  - cramped_room/script-dish
  - cramped_room/script-all
steps_per_teammate: 1M
eval: {test_episodes: 32, recognition_episodes: 2}
# The paper's Table 1 critic rate (1e-4), DOP's TD(lambda) of 0.8 and one pass of 8 actor steps per
# batch at 5e-4 learn too slowly for a budget of minutes (docs/learners.md has the comparison), so
# the quick start raises the critic rate and lambda, learns from every batch twice with the actor's
# rate doubled, and ends exploration within the first 200k steps of each teammate. It lowers the
# hyper-network's Adam rate (Table 1: 1e-3) to 1e-4: a generated actor weight is the sum of about
# 20 hyper-network weights times their inputs, so one Adam step moves it some 20 times as far as
# one step on a plain actor weight. With the feeder, Concord's return rose and fell back to 0 at
# 2e-4 (the policy's entropy sank); at 1e-4 it learned as fast as Vanilla.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 1.0e-4, updates_per_batch: 2,
          lr_actor: 1.0e-3}
