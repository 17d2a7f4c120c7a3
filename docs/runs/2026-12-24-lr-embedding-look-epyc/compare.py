"""Side by side: two Concord runs of the same seed (P_t(t), P after the stream, metrics)."""
import sys
from pathlib import Path
import numpy as np
from concordctl.report.runs import load_run

pairs = [a.split("=", 1) for a in sys.argv[1:]]  # label=path[:as]
runs = []
for label, p in pairs:
    path, _, as_ = p.partition(":")
    runs.append((label, load_run(Path(path), as_)))
names = runs[0][1].teammates
print("| teammate | " + " | ".join(l for l, _ in runs) + " |")
print("|---|" + "---:|" * len(runs))
for i, n in enumerate(names):
    print(f"| {n} | " + " | ".join(f"{r.P[i, i]:.1f} / {r.P[i, -1]:.1f}" for _, r in runs) + " |")
for lab, sl in (("8 MEP", slice(0, 8)), ("4 HSP", slice(8, 12))):
    print(f"| mean of the {lab} | " + " | ".join(
        f"{np.mean(np.diag(r.P)[sl]):.1f} / {np.mean(r.P[sl, -1]):.1f}" for _, r in runs) + " |")
for k in ("average", "forgetting", "forward_transfer"):
    print(k, [(l, round(r.metrics.get(k), 1) if r.metrics.get(k) is not None else None) for l, r in runs])
