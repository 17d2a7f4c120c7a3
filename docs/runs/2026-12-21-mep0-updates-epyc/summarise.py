"""Summarise runs (#21 diagnostics): training return per quarter of the run, entropy, adv_rms and
actor_update over its last quarter, P_t(t) from eval/matrix.json, env steps/s."""
import json, sys, glob, os
import numpy as np
rows = []
for run in sorted(sys.argv[1:]):
    cs = [json.loads(l) for l in open(os.path.join(run, "curves.jsonl"))]
    n = len(cs)
    q = lambda key, a, b: np.mean([c.get(key, np.nan) for c in cs[int(a * n):max(int(b * n), int(a * n) + 1)]])
    P = None
    mp = os.path.join(run, "eval", "matrix.json")
    if os.path.exists(mp):
        P = json.load(open(mp))["P"][-1][-1]
    st = json.load(open(os.path.join(run, "state.json")))
    print(f"{os.path.basename(run):40s} ret q1..q4 " + " ".join(f"{q('train_return', a/4, (a+1)/4):6.1f}" for a in range(4))
          + f" | ent {q('entropy', .75, 1):.2f} adv {q('adv_rms', .75, 1):.4f} upd {q('actor_update', .75, 1):.3f}"
          f" | P {P} | {st.get('steps_per_s', 0):.0f} st/s")
