"""Which way round the ring the 2019 players of coordination_ring move: per game and seat, the moves
that change the chef's angle about the ring's centre (2, 2), and the share of them one way round
(the sign of (position - centre) x step). 0.5: as often one way as the other; near 1 or 0: one way."""
import numpy as np
from concordctl.envs.overcooked import human_data as hd

print("split worker steps | seat 0: moves round, share one way | seat 1: moves round, share one way | final score")
for split in ("train", "test"):
    for g in hd.load_games(split, "coordination_ring"):
        c = np.array([2.0, 2.0])
        res = []
        for seat in (0, 1):
            p = np.array([s["players"][seat]["position"] for s in g.states], dtype=float)
            d = np.diff(p, axis=0)
            r = p[:-1] - c
            cross = r[:, 0] * d[:, 1] - r[:, 1] * d[:, 0]
            moves = cross != 0
            res.append(f"{int(moves.sum()):4d} {float(np.mean(cross[moves] > 0)):.2f}")
        print(f"{split:5s} {g.worker:3d} {len(g.states):5d} | {res[0]} | {res[1]} | {float(g.score[-1]):.0f}")
