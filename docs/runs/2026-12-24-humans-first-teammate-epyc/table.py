"""The first-teammate table of docs/learners.md ("Concord on the human proxies' first teammate"): training
return over each quarter of humans-0's 1M env steps and the policy's entropy at the end, per arm and seed.
The spec's own arm (Concord and Vanilla as humans_cramped_room sets them) is teammate 1 of the grid's runs in
../2026-12-24-humans-cramped-room-1m-epyc (the same configuration up to there). Run from the repository root:
    python docs/runs/2026-12-24-humans-first-teammate-epyc/table.py"""
import glob, json, os
import numpy as np
D = os.path.dirname(os.path.abspath(__file__))
GRID = os.path.join(os.path.dirname(D), "2026-12-24-humans-cramped-room-1m-epyc")


def first(path):
    rows = [r for r in map(json.loads, open(path)) if r["stage"] == 1]
    return rows if rows and rows[-1]["task_steps"] >= 1_000_000 else None  # None: still training


def quarters(rows):
    n = rows[-1]["task_steps"]
    q = [[r["train_return"] for r in rows if k * n / 4 < r["task_steps"] <= (k + 1) * n / 4] for k in range(4)]
    return [float(np.mean(x)) for x in q]


def end_entropy(rows):
    return float(np.mean([r["entropy"] for r in rows[-4:]]))  # the last four iterations


def p11(run):
    """P_1(1) and the h-proxy's return after teammate 1, from the run's eval matrix (32 test games each)."""
    m = os.path.join(run, "eval", "matrix.json")
    if not os.path.exists(m):
        return None
    rec = json.load(open(m))
    return rec["P"][0][0], rec["extra"]["P"][0][0]


arms, evals, base = {}, {}, {}  # (algo, arm) -> {seed: rows}, {seed: (P_1(1), h-proxy)}; algo -> the grid's settings


def add(curves, arm_of):
    """The run of ``curves`` under the arm ``arm_of(config)`` names (None: not in the table), once it has
    finished its first teammate."""
    cfg = json.load(open(os.path.join(os.path.dirname(curves), "config.json")))
    arm, rows = arm_of(cfg), first(curves)
    if arm is not None and rows:
        arms.setdefault((cfg["algo"], arm), {})[cfg["seed"]] = rows
        evals.setdefault((cfg["algo"], arm), {})[cfg["seed"]] = p11(os.path.dirname(curves))
    return cfg


for c in sorted(glob.glob(GRID + "/humans_cramped_room__*__s*/curves.jsonl")):
    cfg = add(c, lambda cfg: "spec" if cfg["algo"] in ("concord", "vanilla") else None)
    base.setdefault(cfg["algo"], cfg["learner"])
for c in sorted(glob.glob(D + "/*/curves.jsonl")):  # an arm: the settings where its config differs from the grid's
    add(c, lambda cfg: "+".join(f"{k}={v}" for k, v in sorted(cfg["learner"].items()) if v != base[cfg["algo"]][k]))

print("| learner | arm | seeds | P_1(1), per seed | mean | h-proxy after 1, mean | training return, quarters 1 / 2 / 3 / 4 "
      "(mean of seeds) | last quarter, per seed | entropy at the end, per seed |")
print("|---|---|---|---|---:|---:|---|---|---|")
for (algo, arm), by in sorted(arms.items(), key=lambda kv: (kv[0][0] != "vanilla", kv[0][1] != "spec", kv[0][1])):
    seeds = sorted(by)
    qs = np.mean([quarters(by[s]) for s in seeds], axis=0)
    ev = [evals[(algo, arm)][s] for s in seeds]
    pe = " / ".join("-" if e is None else f"{e[0]:.1f}" for e in ev)
    got = [e for e in ev if e is not None]
    pm = f"{np.mean([e[0] for e in got]):.1f}" if got else "-"
    hm = f"{np.mean([e[1] for e in got]):.1f}" if got else "-"
    print(f"| {algo} | {arm} | {', '.join(map(str, seeds))} | {pe} | {pm} | {hm} | {' / '.join(f'{v:.1f}' for v in qs)} | "
          f"{' / '.join(f'{quarters(by[s])[3]:.1f}' for s in seeds)} | "
          f"{' / '.join(f'{end_entropy(by[s]):.2f}' for s in seeds)} |")
