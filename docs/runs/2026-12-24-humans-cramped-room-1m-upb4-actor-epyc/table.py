"""The tables of docs/results.md's second humans_cramped_room grid at 1M a teammate (AMD EPYC, 2026-12-24):
the specs' present settings (updates_per_batch 4, hyper_step actor), from this folder's eval matrices, beside
the first grid (updates_per_batch 2, hyper_step adam; ../2026-12-24-humans-cramped-room-1m-epyc). Mean ± sample
sd over the seeds each learner has. Run from the repository root:
    python docs/runs/2026-12-24-humans-cramped-room-1m-upb4-actor-epyc/table.py"""
import glob, json, os
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
D = os.path.dirname(os.path.abspath(__file__))
OLD = os.path.join(os.path.dirname(D), "2026-12-24-humans-cramped-room-1m-epyc")
NAMES = {"oracle": "Oracle", "ewc": "EWC", "vanilla": "Vanilla", "concord": "Concord",
         "concord-id": "Concord's runs told the teammate (eval matrix --as concord-id)"}


def load(folder, told=None):
    """algo -> {seed: (P, h-proxy row)} for the folder's complete matrices; Concord's runs evaluated
    as concord-id (``told``'s */eval/as-concord-id/) under "concord-id"."""
    runs = {}
    for m in sorted(glob.glob(folder + "/*/eval/matrix.json")
                    + (glob.glob(told + "/*/eval/as-concord-id/matrix.json") if told else [])):
        rec = json.load(open(m))
        if rec["complete"]:
            algo = "concord-id" if "as-concord-id" in m else rec["algo"]
            runs.setdefault(algo, {})[rec["seed"]] = (np.array(rec["P"], float),
                                                     np.array(rec["extra"]["P"][0], float))
    return runs


def ms(xs, sign=False):
    f = (lambda v: f"{v:+.1f}") if sign else (lambda v: f"{v:.1f}")
    return f(np.mean(xs)) + (f" ± {np.std(xs, ddof=1):.1f}" if len(xs) > 1 else "")


runs, old = load(D, D), load(OLD)
order = [a for a in NAMES if a in runs]
n = len(next(iter(next(iter(runs.values())).values()))[0])
print("| learner | seeds | average after 4 | forgetting | forward transfer | P_t(t) | h-proxy after 4 |")
print("|---|---|---:|---:|---:|---:|---:|")
for a in order:
    got = [runs[a][s] for s in sorted(runs[a])]
    print(f"| {NAMES[a]} | {', '.join(map(str, sorted(runs[a])))} | **{ms([average(P) for P, _ in got])}** | "
          f"{ms([forgetting(P) for P, _ in got], sign=True)} | {ms([forward_transfer(P) for P, _ in got])} | "
          f"{ms([np.diag(P).mean() for P, _ in got])} | {ms([h[-1] for _, h in got])} |")
print()
print("Against the first grid (updates_per_batch 2, hyper_step adam), the same seeds: average after 4, P_t(t)")
print("and h-proxy after 4, first grid -> this grid:")
print()
print("| learner | average | P_t(t) | h-proxy after 4 |")
print("|---|---:|---:|---:|")
for a in order:
    seeds = sorted(set(runs[a]) & set(old.get(a, {})))
    if not seeds:
        continue
    cols = []
    for f in (lambda P, h: average(P), lambda P, h: np.diag(P).mean(), lambda P, h: h[-1]):
        cols.append(f"{ms([f(*old[a][s]) for s in seeds])} -> {ms([f(*runs[a][s]) for s in seeds])}")
    print(f"| {NAMES[a]} | " + " | ".join(cols) + " |")
print()
print("With each proxy set after the whole stream (the last column of P), and in its own turn (P_t(t)):")
print()
print("| teammate | " + " | ".join(NAMES[a] if a != "concord-id" else "Concord told" for a in order) + " |")
print("|---|" + "---:|" * len(order))
for i in range(n):
    print(f"| humans-{i} | " + " | ".join(
        f"{ms([runs[a][s][0][i, -1] for s in runs[a]])} ({ms([runs[a][s][0][i, i] for s in runs[a]])})"
        for a in order) + " |")
print()
print("Per seed, average after 4 (forgetting; P_t(t)):")
print()
seeds = sorted({s for a in order for s in runs[a]})
print("| learner | " + " | ".join(f"seed {s}" for s in seeds) + " |")
print("|---|" + "---|" * len(seeds))
for a in order:
    cells = []
    for s in seeds:
        if s in runs[a]:
            P = runs[a][s][0]
            cells.append(f"{average(P):.1f} ({forgetting(P):+.1f}; {np.diag(P).mean():.1f})")
        else:
            cells.append("not run")
    print(f"| {NAMES[a]} | " + " | ".join(cells) + " |")
