"""The tables of docs/results.md's third human-proxy grid (AMD EPYC, 2026-12-24, evening), from the eval
matrices in this folder. humans_cramped_room: Concord rerun with the specs' present recogniser, beside the second
grid's Oracle, EWC and Vanilla (../2026-12-24-humans-cramped-room-1m-upb4-actor-epyc; only Concord reads the
recogniser settings). humans_coordination_ring: the four learners, the seeds that finished. Concord's rows:
eval/ (main's eval matrix: a recognition before every test episode, the headline), eval-as-run/ (the frozen code's
evaluation as the sweep ran it: one recognition a cell) and eval/as-concord-id/ (told the teammate).
Mean ± sample sd over the seeds each row has. Run from the repository root:
    python docs/runs/2026-12-24-humans-grid3-epyc/table.py"""
import glob, json, os
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
D = os.path.dirname(os.path.abspath(__file__))
OLD = os.path.join(os.path.dirname(D), "2026-12-24-humans-cramped-room-1m-upb4-actor-epyc")
ROWS = {"oracle": "Oracle", "ewc": "EWC", "vanilla": "Vanilla", "concord-id": "Concord told (concord-id)",
        "concord": "Concord", "concord-one-draw": "Concord, one recognition a cell (as the sweep ran)"}


def load(stream):
    """row -> {seed: (P, h-proxy row)} for the complete matrices of ``stream``."""
    out = {}
    sources = [(f"{D}/{stream}__*/eval/matrix.json", None),
               (f"{D}/{stream}__concord__*/eval-as-run/matrix.json", "concord-one-draw"),
               (f"{D}/{stream}__concord__*/eval/as-concord-id/matrix.json", "concord-id")]
    if stream == "humans_cramped_room":
        sources += [(f"{OLD}/{stream}__{a}__*/eval/matrix.json", None) for a in ("oracle", "ewc", "vanilla")]
    for pattern, row in sources:
        for m in sorted(glob.glob(pattern)):
            rec = json.load(open(m))
            if rec["complete"]:
                out.setdefault(row or rec["algo"], {})[rec["seed"]] = (np.array(rec["P"], float),
                                                                       np.array(rec["extra"]["P"][0], float))
    return out


def ms(xs, sign=False):
    f = (lambda v: f"{v:+.1f}") if sign else (lambda v: f"{v:.1f}")
    return f(np.mean(xs)) + (f" ± {np.std(xs, ddof=1):.1f}" if len(xs) > 1 else "")


for stream in ("humans_cramped_room", "humans_coordination_ring"):
    runs = load(stream)
    order = [a for a in ROWS if a in runs]
    if not order:
        continue
    n = len(next(iter(runs[order[0]].values()))[0])
    print(f"## {stream}\n")
    print("| learner | seeds | average after 4 | forgetting | forward transfer | P_t(t) | h-proxy after 4 |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for a in order:
        got = [runs[a][s] for s in sorted(runs[a])]
        print(f"| {ROWS[a]} | {', '.join(map(str, sorted(runs[a])))} | **{ms([average(P) for P, _ in got])}** | "
              f"{ms([forgetting(P) for P, _ in got], sign=True)} | {ms([forward_transfer(P) for P, _ in got])} | "
              f"{ms([np.diag(P).mean() for P, _ in got])} | {ms([h[-1] for _, h in got])} |")
    print("\nWith each proxy set after the whole stream (last column of P), and in its own turn (P_t(t)):\n")
    print("| teammate | " + " | ".join(ROWS[a].split(",")[0] if a != "concord-one-draw" else "Concord, one draw"
                                     for a in order) + " |")
    print("|---|" + "---:|" * len(order))
    for i in range(n):
        print(f"| humans-{i} | " + " | ".join(
            f"{ms([runs[a][s][0][i, -1] for s in runs[a]])} ({ms([runs[a][s][0][i, i] for s in runs[a]])})"
            for a in order) + " |")
    print("\nPer seed, average after 4 (forgetting; P_t(t)):\n")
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
        print(f"| {ROWS[a]} | " + " | ".join(cells) + " |")
    print()
