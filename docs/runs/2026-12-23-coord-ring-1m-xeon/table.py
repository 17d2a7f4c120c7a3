"""The #21 whole-stream table of docs/results.md (2026-12-23, Xeon) from this folder's eval/matrix.json files."""
import json, os
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
D = os.path.dirname(os.path.abspath(__file__)) + '/'
runs = [("Concord, nearest (the stream's test)", "coord_ring_1M__concord__s1"),
        ("Concord, the paper's way", "coord_ring_1M__concord__s1__emb"),
        ("Concord (ID)", "coord_ring_1M__concord__s1__id"),
        ("Vanilla", "coord_ring_1M__vanilla__s0"), ("Oracle", "coord_ring_1M__oracle__s0")]
Ps = {}
for name, r in runs:
    try: Ps[name] = np.array(json.load(open(D + r + '/eval/matrix.json'))['P'], float)
    except FileNotFoundError: pass
labels = ["mep-%d" % i for i in range(8)] + ["hsp-%d" % i for i in range(4)]
names = list(Ps)
print("| teammate | " + " | ".join(f"{n}: own turn / after 12" for n in names) + " |")
print("|---|" + "---|" * len(names))
for i, l in enumerate(labels):
    print(f"| {l} | " + " | ".join(f"{Ps[n][i, i]:.1f} / {Ps[n][i, -1]:.1f}" for n in names) + " |")
print("| mean of the 8 MEP | " + " | ".join(f"**{np.diag(Ps[n])[:8].mean():.1f}** / {Ps[n][:8, -1].mean():.1f}" for n in names) + " |")
print("| mean of the 4 HSP | " + " | ".join(f"{np.diag(Ps[n])[8:].mean():.1f} / {Ps[n][8:, -1].mean():.1f}" for n in names) + " |")
print("| average after 12 / forgetting / forward transfer | " + " | ".join(f"**{average(Ps[n]):.1f}** / {forgetting(Ps[n]):+.1f} / {forward_transfer(Ps[n]):.1f}" for n in names) + " |")
