"""Distinctness and competence of the group proxies, fresh (bc-g) and fine-tuned from the pooled one (bc-gp).
Usage: diag2.py LAYOUT SEED EPISODES [ZOO]  (without ZOO the proxies are built here, workers left out)."""
import sys, json, numpy as np
from concordctl.zoo import bc
from concordctl.envs.overcooked import human_data as hd
from concordctl.teammates.store import Zoo
from concordctl.teammates.play import Team, play, self_play
lay, seed, episodes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
names = ["bc-pooled"] + [f"bc-g{k}" for k in range(4)] + [f"bc-gp{k}" for k in range(4)]
if len(sys.argv) > 4:
    with Zoo(sys.argv[4]) as z:
        recs = {n: z.policy(f"{lay}/{n}/final") for n in names}
else:
    built = bc.build_bc_proxies(lay, "default", seed=seed, workers=False, groups=4, pair_episodes=10, h_proxy=False)
    recs = {r.id.split("/")[1]: r for r in built}
cfg = bc.BUDGETS["default"]
games = hd.load_games("train", lay)
train = bc.human_dataset(lay, "train", games=games)
pooled_val = bc._validation_mask(len(train), cfg["val_fraction"], seed, bc.chunk_groups(train, cfg["chunk"]))
groups = bc.worker_groups(train, 4)
out = {"layout": lay, "seed": seed, "episodes": episodes, "groups": groups,
       "human_human_per_group": [round(bc.human_human_return([g for g in games if g.worker in ws])["per_horizon"], 1) for ws in groups],
       "best_epoch": {n: r.provenance["training"]["best_epoch"] for n, r in recs.items()},
       "val_samples_per_group": [int((np.isin(train.worker, ws) & pooled_val).sum()) for ws in groups]}
out["ce_moves_on_group_val"] = {n: [round(bc.evaluate(r.network(), train.obs[m], train.actions[m])["cross_entropy_no_stay"], 3)
                                    for m in [np.isin(train.worker, ws) & pooled_val for ws in groups]] for n, r in recs.items()}
for fam in ("bc-g", "bc-gp"):
    team = Team.from_records([recs[f"{fam}{k}"] for k in range(4)])
    M = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            M[i, j] = play(lay, team, np.full(episodes, i), team, np.full(episodes, j), seed=seed * 100 + i * 4 + j).sparse_return.mean()
    out[f"crossplay_{fam}"] = M.round(1).tolist()
    out[f"{fam}_diag_minus_offdiag"] = round(float(np.mean(np.diag(M)) - (M.sum() - np.trace(M)) / 12), 1)
team = Team.from_records([recs["bc-pooled"]])
out["pooled_self_play"] = round(float(play(lay, team, np.zeros(episodes, int), team, np.zeros(episodes, int), seed=seed * 100 + 99).sparse_return.mean()), 1)
json.dump(out, open(f"/tmp/proxies_{lay}_s{seed}.json", "w"), indent=1)
print(json.dumps({k: v for k, v in out.items() if k != "ce_moves_on_group_val"}))
