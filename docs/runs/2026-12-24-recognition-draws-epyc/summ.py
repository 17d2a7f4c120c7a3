"""One recognition draw a cell (recognition_draws 1, the evaluation before 2026-12-24) against one
before every test episode (32), over four evaluation seeds, on the second humans_cramped_room grid's
Concord checkpoints (docs/runs/2026-12-24-humans-cramped-room-1m-upb4-actor-epyc). Reads out/*.json
(eval matrix --json) and prints, per run and D, the average after the 4 teammates at each evaluation
seed, their mean and standard deviation, and the mean over cells of each cell's s.d. across seeds."""
import json
import sys
from pathlib import Path

import numpy as np

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
seeds = [12345, 1, 2, 3]
print("run  D   average at eval seeds 12345, 1, 2, 3        mean    s.d.   cell s.d. (final column, 5 rows)")
rows = {}
for s in (0, 1, 2):
    for D in (1, 32):
        avgs, cells = [], []
        for seed in seeds:
            m = json.loads((out / f"s{s}_seed{seed}_D{D}.json").read_text())
            avgs.append(m["metrics"]["average"])
            final = [row[-1] for row in m["P"]] + [row[-1] for row in m.get("extra", {}).get("P", [])]
            cells.append(final)
        cells = np.array(cells)
        rows[(s, D)] = avgs
        print(f"s{s}  {D:>2}  " + "  ".join(f"{a:6.1f}" for a in avgs)
              + f"   {np.mean(avgs):6.1f}  {np.std(avgs, ddof=1):5.1f}   {cells.std(0, ddof=1).mean():5.1f}")
for D in (1, 32):
    per_seed = np.array([rows[(s, D)] for s in (0, 1, 2)])  # [run, eval seed]
    grid = per_seed.mean(0)  # the grid's mean over the 3 runs, at each eval seed
    print(f"grid mean over the 3 runs, D {D:>2}: " + "  ".join(f"{g:6.1f}" for g in grid)
          + f"   s.d. over eval seeds {np.std(grid, ddof=1):.1f}")
