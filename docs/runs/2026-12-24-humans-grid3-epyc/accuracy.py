"""Recognition accuracy after the whole stream, from each Concord run's eval/embeddings.json (main's evaluation:
a draw of 2 recognition episodes before every test episode): the share of draws whose mean prediction is nearest
to the proxy set's own learned embedding (what recognition_output: nearest plays). Run from the repository root:
    python docs/runs/2026-12-24-humans-grid3-epyc/accuracy.py"""
import glob, json, os
import numpy as np
D = os.path.dirname(os.path.abspath(__file__))
for f in sorted(glob.glob(f"{D}/*__concord__*/eval/embeddings.json")):
    e = json.load(open(f))
    L = np.array(e["learned"])
    N = len(L)
    groups = {}
    for p in e["predicted"]:
        groups.setdefault((p["teammate"], p.get("draw", 0)), []).append(p["z"])
    hits = {}
    for (tm, _), zs in groups.items():
        if tm < N:
            z = np.mean(zs, 0)
            hits.setdefault(tm, []).append(int(np.argmin(((L - z) ** 2).sum(1)) == tm))
    per = [np.mean(hits[t]) for t in sorted(hits)]
    print(f"{os.path.basename(os.path.dirname(os.path.dirname(f)))}: {np.mean(per):.2f} "
          f"(per proxy set: {', '.join(f'{a:.2f}' for a in per)}; {len(hits[0])} draws each)")
