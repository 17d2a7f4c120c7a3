# The first quick-start stream (until the scripted role teammates): 3 trained teammates on cramped_room.
# At 500k steps per teammate the learners barely learn with them (docs/results.md, second part).
# `--mep 1` stores its single member as self-play (kind sp, cramped_room/sp-0/...), `--mep 2` or
# more as kind mep; the first selector takes either.
name: cramped_room_pop
description: >-
  Population stream on cramped_room: one self-play/MEP final and two HSP finals, 500k env steps
  each. Build the zoo with `concordctl zoo build --layout cramped_room --mep 1 --hsp 2 --budget quick`.
env: {family: overcooked, layout: cramped_room, horizon: 400}
zoo: zoo/cramped_room.h5
zoo_budget: quick       # the `zoo build --budget` its teammates come from
teammates:
  - select: {kind: [mep, sp], checkpoint: final, count: 1}
  - select: {kind: hsp, checkpoint: final, count: 2}
steps_per_teammate: 500k
eval: {test_episodes: 32, recognition_episodes: 2}
# The paper's Table 1 critic rate (1e-4) and DOP's TD(lambda) of 0.8 learn too slowly for a budget of
# minutes (docs/learners.md has the comparison), so the quick start raises both, and ends
# exploration within the first 200k steps of each teammate. It lowers the hyper-network's Adam rate
# (Table 1: 1e-3): every hyper-network weight moves many generated actor weights at once, and at
# 1e-3 Concord's actor often collapsed onto a single action within the first teammate.
learner: {lr_critic: 1.0e-3, td_lambda: 0.95, epsilon_steps: 200000, lr_hyper: 2.0e-4}
