#!/bin/bash
# diag.sh SEED: the recogniser diagnostics on humans_cramped_room's Concord run of that seed (copies in /work/runs/diag2)
set -e
S=$1; cd /work/wt_h2; export PYTHONPATH=/work/wt_h2
R=/work/runs/diag2/humans_cramped_room__concord__s$S; Q=docs/runs/2026-12-21-recogniser-epyc
C="python -m concordctl.cli.main"
log() { echo "s$S $1 $(date -u +%T)" >> /work/runs/diag2/times.txt; }
log start
[ -d $R ] || cp -r /work/runs/humans2/humans_cramped_room__concord__s$S $R
[ -f $R/eval/as-concord-id/matrix.json ] || $C eval matrix --run $R --as concord-id > /work/runs/diag2/s${S}_id.out 2>&1
log id
nn() {  # copy $1 to $1__nn with recognition_output nearest, and evaluate it
  rm -rf $1__nn; cp -r $1 $1__nn; rm -rf $1__nn/eval
  python - $1__nn/config.json <<'PY'
import json, sys
p = sys.argv[1]; c = json.load(open(p)); c["learner"]["recognition_output"] = "nearest"; json.dump(c, open(p, "w"), indent=2)
PY
  $C eval matrix --run $1__nn > $1__nn.eval.out 2>&1
}
nn $R; log nn
python $Q/recognition_accuracy.py $R 1,2,3,4 own > /work/runs/diag2/s${S}_acc_own.txt 2>&1; log acc_own
rm -rf ${R}__reset
python $Q/retrain_recogniser.py $R ${R}__reset recogniser_epochs=500 recogniser_patience=100 recogniser_reset=true > /work/runs/diag2/s${S}_reset.out 2>&1
$C eval matrix --run ${R}__reset > ${R}__reset.eval.out 2>&1; log reset
nn ${R}__reset; log reset_nn
python $Q/recognition_accuracy.py ${R}__reset 1,2,3,4 own > /work/runs/diag2/s${S}_acc_reset.txt 2>&1; log done
