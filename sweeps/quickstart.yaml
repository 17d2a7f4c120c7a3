# The quick start's comparison as a sweep: Concord and Vanilla on the quickstart stream, 3 seeds.
# Needs the scripted zoo: concordctl zoo build --layout cramped_room --scripted
#   concordctl sweep sweeps/quickstart.yaml                  # local processes, one per core
name: quickstart3
streams: [quickstart]
learners: [concord, vanilla]
seeds: 3
