"""The table of docs/learners.md's "Recognising the human proxies": each humans_cramped_room Concord run of the
2026-12-24 grid at the specs' present settings, its checkpoints evaluated five ways. Run from the repository root:
    python docs/runs/2026-12-24-humans-recognition-epyc/summ.py
Reads the grid's matrices (../2026-12-24-humans-cramped-room-1m-upb4-actor-epyc: eval/, and eval/as-concord-id/ told
the teammate) and this folder's copies
(S = seed): humans_cramped_room__concord__sS__nn (recognition_output nearest), __reset (the recogniser retrained after every
teammate afresh, 500 epochs, patience 100), __reset__nn (both), and the recognition_accuracy.py outputs."""
import glob, json, os, re
import numpy as np
from concordctl.evaluation.metrics import average, forgetting, forward_transfer
D = os.path.dirname(os.path.abspath(__file__))
GRID = os.path.join(os.path.dirname(D), "2026-12-24-humans-cramped-room-1m-upb4-actor-epyc")
R = "humans_cramped_room__concord__s{}"
WAYS = [("recognised, the run's recogniser (the grid's)", GRID, "", "eval/matrix.json"),
        ("told the teammate (Concord (ID))", GRID, "", "eval/as-concord-id/matrix.json"),
        ("the run's recogniser, nearest", D, "__nn", "eval/matrix.json"),
        ("retrained recogniser (reset, 500 epochs)", D, "__reset", "eval/matrix.json"),
        ("retrained recogniser, nearest", D, "__reset__nn", "eval/matrix.json")]
seeds = sorted(int(m.group(1)) for p in glob.glob(D + "/" + R.format("*") + "__nn")
               if (m := re.fullmatch(R.format(r"(\d+)") + "__nn", os.path.basename(p))))


def ms(xs, sign=False):
    f = (lambda v: f"{v:+.1f}") if sign else (lambda v: f"{v:.1f}")
    return f(np.mean(xs)) + (f" ± {np.std(xs, ddof=1):.1f}" if len(xs) > 1 else "")


print("| evaluated | P_t(t), mean of the 4 (seeds " + " / ".join(map(str, seeds)) + ") | average after 4 (seeds) | mean ± sd "
      "| forgetting | forward transfer | h-proxy after 4 |")
print("|---|---|---|---:|---:|---:|---:|")
for name, folder, suffix, rel in WAYS:
    Ps, hs = [], []
    for s in seeds:
        p = os.path.join(folder, R.format(s) + suffix, rel)
        if not os.path.exists(p):
            break
        rec = json.load(open(p))
        Ps.append(np.array(rec["P"], float)); hs.append(rec["extra"]["P"][0][-1])
    if len(Ps) < len(seeds):
        print(f"| {name} | (missing) | | | | | |"); continue
    print(f"| {name} | " + " / ".join(f"{np.diag(P).mean():.1f}" for P in Ps) + " | "
          + " / ".join(f"{average(P):.1f}" for P in Ps) + f" | **{ms([average(P) for P in Ps])}** | "
          f"{ms([forgetting(P) for P in Ps], sign=True)} | {ms([forward_transfer(P) for P in Ps])} | {ms(hs)} |")
print()
print("Share of 32 trials of 2 random-play episodes that name the right teammate (nearest learned embedding),")
print("per checkpoint, mean over the teammates met (and the worst teammate):")
print()
print("| recogniser | seed | checkpoint 1 | 2 | 3 | 4 |")
print("|---|---|---|---|---|---|")
for name, f in (("the run's own", "s{}_acc_own.txt"), ("retrained (reset, 500 epochs)", "s{}_acc_reset.txt")):
    for s in seeds:
        p = os.path.join(D, f.format(s))
        if not os.path.exists(p):
            continue
        cells = []
        for line in open(p):
            m = re.match(r"checkpoint (\d+) own: mean ([\d.]+); per teammate (.*)", line)
            if m:
                cells.append(f"{m.group(2)} ({min(map(float, m.group(3).split())):.2f})")
        print(f"| {name} | {s} | " + " | ".join(cells) + " |")
