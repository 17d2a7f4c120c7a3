#!/bin/bash
# 1 then 3a
cd /work/wt_h3; export PYTHONPATH=/work/wt_h3
L=/work/runs/h3logs
echo "B cramped concord start $(date -u +%T)" >> $L/times.txt
python -m concordctl.cli.main sweep sweeps/humans.yaml --streams humans_cramped_room --algos concord --seeds 0,1,2 --jobs 1 --results /work/runs/humans3 --no-report --json > $L/B_cramped.out 2> $L/B_cramped.err
echo "B cramped concord end $(date -u +%T) rc $?" >> $L/times.txt
while [ ! -f zoo/coordination_ring_humans.h5.done ]; do sleep 30; done
echo "B ring s1 concord,oracle start $(date -u +%T)" >> $L/times.txt
python -m concordctl.cli.main sweep sweeps/humans.yaml --streams humans_coordination_ring --algos concord,oracle --seeds 1 --jobs 1 --results /work/runs/humans3ring_s1a --no-report --json > $L/B_ring_s1.out 2> $L/B_ring_s1.err
echo "B ring s1 end $(date -u +%T) rc $?" >> $L/times.txt
