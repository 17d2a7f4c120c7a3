#!/bin/bash
# main's evaluation of each finished Concord run of the third grid, on a copy: eval-as-run/ = the sweep's, eval/ = main's
# (a recognition before every test episode), eval/as-concord-id/ = told. Usage: eval_h3.sh RUN_FOLDER...
cd /work/main
for r in "$@"; do
  b=$(basename $r); c=/work/runs/h3eval/$b
  [ -f $r/eval/matrix.json ] || { echo "skip $b (not evaluated)"; continue; }
  [ -f $c/eval/as-concord-id/matrix.json ] && { echo "done $b"; continue; }
  rm -rf $c; mkdir -p /work/runs/h3eval; cp -r $r $c; mv $c/eval $c/eval-as-run
  t0=$(date +%s)
  python -m concordctl.cli.main eval matrix --run $c --json > $c/eval_main.out 2> $c/eval_main.err
  python -m concordctl.cli.main eval matrix --run $c --as concord-id --json > $c/eval_id.out 2> $c/eval_id.err
  echo "$b $(date -u +%T) $(( $(date +%s)-t0 )) s" >> /work/runs/h3eval/times.txt
done
