"""Summarise stream runs (#21): P_t(t) per teammate, the last row, average, forgetting, forward transfer."""
import json, os, sys
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
for run in sys.argv[1:]:
    mp = os.path.join(run, "eval", "matrix.json")
    if not os.path.exists(mp):
        print(f"{os.path.basename(run):14s} (no matrix yet)"); continue
    P = np.array(json.load(open(mp))["P"], dtype=float)
    n = P.shape[1]
    sp = os.path.join(run, "state.json")
    st = json.load(open(sp)) if os.path.exists(sp) else {}
    diag = [P[t, t] for t in range(n)]
    print(f"{os.path.basename(run.rstrip('/')):14s} Ptt " + " ".join(f"{x:6.1f}" for x in diag) + f" | mean {np.mean(diag):6.1f}"
          f" | after all " + " ".join(f"{x:6.1f}" for x in P[:, -1]) + f" | avg {average(P):6.1f} forg {forgetting(P):6.1f}"
          f" ft {forward_transfer(P):6.1f} | {st.get('steps_per_s', 0):.0f} st/s")
