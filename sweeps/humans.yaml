# Issue #24's streams of real people: Concord against Oracle, EWC and Vanilla DOP, each stream's four
# behaviour-cloned proxy sets of groups of the 2019 players met one after another, 3 seeds, at the
# specs' own 1M env steps a teammate (4M a run). The earlier humans_cramped_room grid ran at 150k a
# teammate, where no learner learned (docs/results.md). The zoos must exist first (4-12 min each, docs/zoo.md):
#   concordctl zoo build --layout cramped_room --bc-human --bc-groups 4 --budget default
#   concordctl zoo build --layout coordination_ring --bc-human --bc-groups 4 --budget default --out zoo/coordination_ring_humans.h5
# then, a stream at a time (12 runs; about 2 h at two at a time on a 2-core AMD EPYC, estimated from
# coord_ring_1M's rates: Vanilla and EWC about 16 min a run, Concord about 20, Oracle about 30):
#   concordctl sweep sweeps/humans.yaml --streams humans_cramped_room --jobs 2
name: humans
description: Concord against Oracle, EWC and Vanilla DOP on the streams of 2019 players' proxies (cramped_room, coordination_ring)
streams: [humans_cramped_room, humans_coordination_ring]
learners: [concord, oracle, ewc, vanilla]
seeds: [0, 1, 2]
report:
  out: results/humans-report
  reference: concord
