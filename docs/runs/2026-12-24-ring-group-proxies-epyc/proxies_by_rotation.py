"""diag2 with the workers grouped by their game's rotation around the ring (share of moves one way round)."""
import sys, numpy as np
from concordctl.zoo import bc
from concordctl.envs.overcooked import human_data as hd
GROUPS = [[12, 18], [14, 17], [1, 2], [3, 11]]  # ordered by rotation share, from rotation.py
bc.worker_groups = lambda data, n, by="stay_share": [list(g) for g in GROUPS]
sys.argv = ["diag2.py", "coordination_ring", sys.argv[1], "50"]
src = open("docs/runs/2026-12-24-ring-group-proxies-epyc/proxies.py").read().replace('open(f"/tmp/proxies_{lay}_s{seed}.json"', 'open(f"/tmp/proxies_by_rotation_s{seed}.json"')
exec(compile(src, "diag2", "exec"))
