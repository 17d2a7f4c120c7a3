"""#21's grid tables of docs/results.md (coord_ring_1M on the reference zoo, AMD EPYC) from this
folder's eval matrices: every run folder here, and each Concord run's eval/as-concord-id/ (told the
teammate). Mean ± sample sd over the seeds each learner has. Run from the repository root:
    python docs/runs/2026-12-24-coord-ring-1m-grid-epyc/table.py"""
import glob, json, os
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
D = os.path.dirname(os.path.abspath(__file__))
NAMES = {"concord": "Concord", "concord-id": "Concord (ID)", "oracle": "Oracle", "ewc": "EWC", "clear": "CLEAR",
         "vanilla": "Vanilla"}
runs = {}  # algo -> {seed: P}
for m in sorted(glob.glob(D + "/*/eval/matrix.json") + glob.glob(D + "/*/eval/as-*/matrix.json")):
    rec = json.load(open(m))
    if rec["complete"]:
        assert rec["seed"] not in runs.get(rec["algo"], {}), f"{m}: {rec['algo']} seed {rec['seed']} twice"
        runs.setdefault(rec["algo"], {})[rec["seed"]] = np.array(rec["P"], float)
order = [a for a in NAMES if a in runs]
labels = [f"mep-{i}" for i in range(8)] + [f"hsp-{i}" for i in range(4)]


def ms(xs, sign=False):
    f = (lambda v: f"{v:+.1f}") if sign else (lambda v: f"{v:.1f}")
    return f(np.mean(xs)) + (f" ± {np.std(xs, ddof=1):.1f}" if len(xs) > 1 else "")


print("| learner | seeds | average after 12 | forgetting | forward transfer | P_t(t), 8 MEP | P_t(t), 4 HSP | after 12: 8 MEP / 4 HSP |")
print("|---|---|---:|---:|---:|---:|---:|---:|")
for a in order:
    Ps = [runs[a][s] for s in sorted(runs[a])]
    print(f"| {NAMES[a]} | {', '.join(map(str, sorted(runs[a])))} | **{ms([average(P) for P in Ps])}** | "
          f"{ms([forgetting(P) for P in Ps], sign=True)} | {ms([forward_transfer(P) for P in Ps])} | "
          f"{ms([np.diag(P)[:8].mean() for P in Ps])} | {ms([np.diag(P)[8:].mean() for P in Ps])} | "
          f"{ms([P[:8, -1].mean() for P in Ps])} / {ms([P[8:, -1].mean() for P in Ps])} |")
print()
print("Per seed, average after 12 (forgetting; forward transfer):")
print()
seeds = sorted({s for a in order for s in runs[a]})
print("| learner | " + " | ".join(f"seed {s}" for s in seeds) + " |")
print("|---|" + "---|" * len(seeds))
for a in order:
    cells = [f"{average(runs[a][s]):.1f} ({forgetting(runs[a][s]):+.1f}; {forward_transfer(runs[a][s]):.1f})"
             if s in runs[a] else "—" for s in seeds]
    print(f"| {NAMES[a]} | " + " | ".join(cells) + " |")
print()
print("Per teammate, mean over seeds: own turn P_t(t) / after all 12 P_t(12) / before its turn P_t(t-1):")
print()
print("| teammate | " + " | ".join(NAMES[a] for a in order) + " |")
print("|---|" + "---|" * len(order))
mean = {a: np.mean([runs[a][s] for s in runs[a]], 0) for a in order}
for i, l in enumerate(labels):
    print(f"| {l} | " + " | ".join(f"{mean[a][i, i]:.1f} / {mean[a][i, -1]:.1f} / "
                                     + ("—" if i == 0 else f"{mean[a][i, i - 1]:.1f}") for a in order) + " |")
print()
print("| run | env steps/s | seconds: total / rollout / critic / actor / after each teammate |")
print("|---|---:|---|")
for st in sorted(glob.glob(D + "/*/state.json")):
    s = json.load(open(st))
    if not s.get("complete"):
        continue
    sec = s["seconds"]
    after = sum(v for k, v in sec.items() if k not in ("setup", "rollout", "critic", "actor", "checkpoint", "total"))
    print(f"| {os.path.basename(os.path.dirname(st))} | {s['steps_per_s']:,.0f} | {sec['total']:,.0f} / "
          f"{sec['rollout']:,.0f} / {sec['critic']:,.0f} / {sec['actor']:,.0f} / {after:,.0f} |")
