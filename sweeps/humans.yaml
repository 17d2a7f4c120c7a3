# Issue #24's streams of real people: Concord against Oracle, EWC and Vanilla DOP, each stream's four
# behaviour-cloned proxy sets of groups of the 2019 players met one after another, 3 seeds, at the
# specs' own 1M env steps a teammate (4M a run). docs/results.md has two humans_cramped_room grids
# made before the specs' present settings: at 150k a teammate no learner learned; at 1M with two passes
# over each batch and the paper's Adam step, Concord learned each proxy set to a third of Vanilla's.
# The zoos must exist first (4-12 min each, docs/zoo.md; cramped_room's took 3.5 min on 2026-12-24):
#   concordctl zoo build --layout cramped_room --bc-human --bc-groups 4 --budget default
#   concordctl zoo build --layout coordination_ring --bc-human --bc-groups 4 --budget default --out zoo/coordination_ring_humans.h5
# then, a stream at a time, a seed at a time (so a cut-off grid keeps whole seeds):
#   for s in 0 1 2; do concordctl sweep sweeps/humans.yaml --streams humans_cramped_room --seeds $s --jobs 2; done
# Measured on a 2-core AMD EPYC at the old two passes: 31 min a seed (runs: Concord 13 min, Vanilla and
# EWC 10, Oracle 20). Four passes cost about a third of the throughput on Coord. Ring, so expect about
# 45 min a seed now: measured, 40.5 min for seed 0 of the second grid with nothing beside it (Concord 17 min,
# Oracle 26, EWC and Vanilla 14). The recogniser the specs now train (coord_ring_1M's) adds about 6 min a
# Concord run (measured retraining it on that grid's checkpoints, three processes on two cores).
name: humans
description: Concord against Oracle, EWC and Vanilla DOP on the streams of 2019 players' proxies (cramped_room, coordination_ring)
streams: [humans_cramped_room, humans_coordination_ring]
learners: [concord, oracle, ewc, vanilla]
seeds: [0, 1, 2]
report:
  out: results/humans-report
  reference: concord
