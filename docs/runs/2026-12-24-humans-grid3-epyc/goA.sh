#!/bin/bash
# 2 then 3b
cd /work/wt_h3; export PYTHONPATH=/work/wt_h3
L=/work/runs/h3logs
echo "A zoo build start $(date -u +%T)" >> $L/times.txt
python -m concordctl.cli.main zoo build --layout coordination_ring --bc-human --bc-groups 4 --budget default --out zoo/coordination_ring_humans.h5 > $L/A_zoo.out 2> $L/A_zoo.err
rc=$?
echo "A zoo build end $(date -u +%T) rc $rc" >> $L/times.txt
[ $rc -eq 0 ] || exit 1
touch zoo/coordination_ring_humans.h5.done
echo "A ring s0 start $(date -u +%T)" >> $L/times.txt
python -m concordctl.cli.main sweep sweeps/humans.yaml --streams humans_coordination_ring --seeds 0 --jobs 1 --results /work/runs/humans3ring --no-report --json > $L/A_ring_s0.out 2> $L/A_ring_s0.err
echo "A ring s0 end $(date -u +%T) rc $?" >> $L/times.txt
echo "A ring s1 ewc,vanilla start $(date -u +%T)" >> $L/times.txt
python -m concordctl.cli.main sweep sweeps/humans.yaml --streams humans_coordination_ring --algos ewc,vanilla --seeds 1 --jobs 1 --results /work/runs/humans3ring_s1b --no-report --json > $L/A_ring_s1.out 2> $L/A_ring_s1.err
echo "A ring s1 end $(date -u +%T) rc $?" >> $L/times.txt
