#!/bin/bash
# one recognition draw a cell against one before every test episode, on copies of the second grid's Concord runs
cd /work/main
for s in 0 1 2; do
  R=/work/runs/diag3/humans_cramped_room__concord__s$s
  for seed in 12345 1 2 3; do
    for D in 1 32; do
      t0=$(date +%s)
      python -m concordctl.cli.main eval matrix --run $R --json --seed $seed --recognition-draws $D > /work/runs/diag3/out/s${s}_seed${seed}_D${D}.json
      echo "s$s seed $seed D $D rc $? $(( $(date +%s) - t0 )) s" >> /work/runs/diag3/out/times.txt
    done
  done
done
