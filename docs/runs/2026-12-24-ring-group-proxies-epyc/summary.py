"""The table of README.md from the JSON files proxies.py and proxies_by_rotation.py wrote (copied here)."""
import json, sys
from pathlib import Path
import numpy as np

here = Path(__file__).parent
print("file | humans per group | bc-g self-play | bc-gp self-play | pooled | diag-offdiag g / gp | gp best epochs")
for f in sorted(here.glob("*.json")):
    d = json.loads(f.read_text())
    g, gp = np.array(d["crossplay_bc-g"]), np.array(d["crossplay_bc-gp"])
    be = [d["best_epoch"][f"bc-gp{k}"] for k in range(4)]
    print(f"{f.name} | {d['human_human_per_group']} | {np.diag(g).tolist()} | {np.diag(gp).tolist()} | "
          f"{d['pooled_self_play']} | {d['bc-g_diag_minus_offdiag']} / {d['bc-gp_diag_minus_offdiag']} | {be}")
