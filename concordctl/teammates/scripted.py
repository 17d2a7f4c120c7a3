"""Scripted Overcooked teammates with a fixed role, planned from the lossless observation.

HSP's evaluation partners (Yu et al. 2023) are of this kind: rule-based policies that do one part of
the task, such as only putting onions in the pot or only serving soups.  Their best responses
conflict (a feeder needs a partner who serves, a server one who fetches onions), which is what a
continual-coordination stream needs to show forgetting at budgets of minutes.

A :class:`ScriptedPolicy` reads the 26-channel lossless observation of its own chef, picks a goal
from its role and what it holds, and walks the shortest path to a cell facing the goal (distances
are computed once per terrain, by breadth-first search over the floor).  With probability
``1 - p_plan`` it acts uniformly at random instead, which also unsticks the two chefs when they
block each other.  It has no weights; its architecture record is all it is.

Roles:

- ``onion``: fetches onions and puts them in pots that are not full; never touches dishes.
- ``dish``: fetches a dish, waits next to a cooking pot, picks the soup up when it is ready and
  delivers it; never touches onions.
- ``all``: both; it fetches a dish when a soup is cooking or ready and the other chef carries no
  dish, and onions otherwise.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
import torch

from concordctl.errors import ConcordError
from concordctl.teammates.policies import N_ACTIONS, PolicyNet, _require, register

ROLES = ("onion", "dish", "all")
STAY, INTERACT = 4, 5
_DIRS = ((0, -1), (0, 1), (1, 0), (-1, 0))  # north, south, east, west: the engine's action order
# lossless channels (LOSSLESS_CHANNELS in the engine)
_SELF, _OTHER = 0, 1
_POT, _COUNTER, _ONION_D, _TOMATO_D, _DISH_D, _SERVE = 10, 11, 12, 13, 14, 15
_ONIONS_IN_POT, _TOMATOES_IN_POT, _ONIONS_IN_SOUP, _COOK_LEFT, _SOUP_DONE = 16, 17, 18, 20, 21
_DISHES, _ONIONS, _TOMATOES = 22, 23, 24
_TERRAIN = (_POT, _COUNTER, _ONION_D, _TOMATO_D, _DISH_D, _SERVE)


class _Terrain:
    """What a policy needs of a layout's static grid: targets, floor moves and BFS distances."""

    def __init__(self, terrain: np.ndarray):  # [W, H, 6] 0/1, channels of _TERRAIN
        W, H, _ = terrain.shape
        self.W, self.H = W, H
        N = W * H
        solid = terrain.any(-1).reshape(N)
        self.kind = terrain.reshape(N, -1).argmax(-1)  # index into _TERRAIN where solid
        self.targets = np.flatnonzero(solid)  # every non-floor cell is something one can face
        self.target_index = np.full(N, -1, dtype=np.int64)
        self.target_index[self.targets] = np.arange(self.targets.size)
        self.step = np.full((N, 4), -1, dtype=np.int64)  # the floor cell a move leads to (-1: none)
        self.faced = np.full((N, 4), -1, dtype=np.int64)  # the cell a chef faces after turning there
        for x in range(W):
            for y in range(H):
                c = x * H + y
                for d, (dx, dy) in enumerate(_DIRS):
                    nx, ny = x + dx, y + dy
                    if 0 <= nx < W and 0 <= ny < H:
                        n = nx * H + ny
                        self.faced[c, d] = n
                        if not solid[n]:
                            self.step[c, d] = n
        # dist[k, c]: moves from floor cell c to a floor cell next to target k (a large number if none)
        big = 10 * N
        self.dist = np.full((self.targets.size, N), big, dtype=np.int64)
        for k, t in enumerate(self.targets):
            start = [c for c in range(N) if not solid[c] and t in self.faced[c]]
            for c in start:
                self.dist[k, c] = 0
            queue = deque(start)
            while queue:
                c = queue.popleft()
                for d in range(4):
                    n = self.step[c, d]
                    if n >= 0 and self.dist[k, n] > self.dist[k, c] + 1:
                        self.dist[k, n] = self.dist[k, c] + 1
                        queue.append(n)
        self.big = big


_TERRAINS: dict[bytes, _Terrain] = {}


def _terrain(obs0: np.ndarray) -> _Terrain:
    static = np.ascontiguousarray(obs0[:, :, list(_TERRAIN)] > 0)
    key = static.tobytes() + bytes(static.shape)
    if key not in _TERRAINS:
        if len(_TERRAINS) > 64:
            _TERRAINS.clear()
        _TERRAINS[key] = _Terrain(static)
    return _TERRAINS[key]


def plan(obs: np.ndarray, role: str) -> np.ndarray:
    """The planned action ``[B]`` of chef 0 of each observation ``[B, W, H, 26]`` (its own view).
    The batch is one layout (as every batch of the engine is): the terrain is read from the first."""
    B, W, H, C = obs.shape
    if C != 26:
        raise ConcordError(f"scripted policy: needs the 26-channel lossless encoding, got {C} channels")
    ter = _terrain(obs[0])
    flat = obs.reshape(B, W * H, C)
    rows = np.arange(B)
    me = flat[:, :, _SELF].argmax(1)
    other = flat[:, :, _OTHER].argmax(1)
    here = flat[rows, me]  # [B, C]: what chef 0 holds and where it faces
    ori = here[:, 2:6].argmax(1)
    has_onion = (here[:, _ONIONS] > 0) | (here[:, _TOMATOES] > 0)
    has_dish = here[:, _DISHES] > 0
    has_soup = (here[:, _SOUP_DONE] > 0) | (here[:, _ONIONS_IN_SOUP] > 0)
    empty = ~(has_onion | has_dish | has_soup)
    there = flat[rows, other]
    other_serving = (there[:, _DISHES] > 0) | (there[:, _SOUP_DONE] > 0) | (there[:, _ONIONS_IN_SOUP] > 0)

    t = flat[:, ter.targets]  # [B, K, C]
    kind = ter.kind[ter.targets]  # [K]
    is_pot = kind == 0
    ready = is_pot & (t[:, :, _SOUP_DONE] > 0)
    cooking = is_pot & (t[:, :, _COOK_LEFT] > 0) & ~ready
    n_in = t[:, :, _ONIONS_IN_POT] + t[:, :, _TOMATOES_IN_POT]
    idle = is_pot & (t[:, :, _ONIONS_IN_SOUP] == 0) & ~ready & ~cooking
    accepts = idle & (n_in < 3)
    full_idle = idle & (n_in >= 3)  # new dynamics: an interact starts the cooking
    loose = t[:, :, [_ONIONS, _TOMATOES, _DISHES, _SOUP_DONE, _ONIONS_IN_SOUP]].sum(-1) > 0
    free_counter = (kind == 1)[None] & ~loose
    onion_d = np.broadcast_to(kind == 2, (B, kind.size))
    dish_d = np.broadcast_to(kind == 4, (B, kind.size))
    serve = np.broadcast_to(kind == 5, (B, kind.size))

    goal = np.zeros((B, kind.size), dtype=bool)
    act = np.ones(B, dtype=bool)  # interact once facing the goal (else wait there)
    col = lambda m: m[:, None]  # noqa: E731
    serving = role in ("dish", "all")
    feeding = role in ("onion", "all")
    want_dish = np.zeros(B, dtype=bool)
    if role == "dish":
        want_dish = empty
    elif role == "all":
        want_dish = empty & (ready | cooking).any(1) & ~other_serving
    if feeding:
        fetch_onion = empty & ~want_dish
        start = fetch_onion & full_idle.any(1)
        goal |= col(start) & full_idle
        goal |= col(fetch_onion & ~start) & onion_d
        goal |= col(has_onion) & accepts
        wait = has_onion & ~accepts.any(1)  # every pot busy: wait next to one, onion in hand
        goal |= col(wait) & is_pot[None]
        act &= ~wait
    else:
        goal |= col(has_onion) & free_counter  # a stray onion in hand: put it down
    if serving:
        goal |= col(want_dish) & dish_d
        soon = (ready | cooking).any(1)
        goal |= col(has_dish & ready.any(1)) & ready
        goal |= col(has_dish & ~ready.any(1) & soon) & cooking
        goal |= col(has_dish & ~soon) & is_pot[None]
        act &= ~(has_dish & ~ready.any(1))
        goal |= col(has_soup) & serve
    else:
        goal |= col(has_dish | has_soup) & free_counter

    # walk: distance to the nearest goal from every cell, then the best move that is not blocked
    dist = np.where(goal[:, :, None], ter.dist[None], ter.big).min(1)  # [B, N]
    nxt = ter.step[me]  # [B, 4]
    blocked = (nxt < 0) | (nxt == other[:, None])
    move_cost = np.where(blocked, ter.big + 1, np.take_along_axis(dist, np.maximum(nxt, 0), 1))
    best = move_cost.argmin(1)
    action = np.where(move_cost[rows, best] < dist[rows, me], best, STAY)
    # facing: next to a goal, turn to it (a move into a solid cell only turns) and interact
    faced_goal = np.zeros((B, 4), dtype=bool)
    for d in range(4):
        f = ter.faced[me, d]
        k = np.where(f >= 0, ter.target_index[np.maximum(f, 0)], -1)
        faced_goal[:, d] = (k >= 0) & goal[rows, np.maximum(k, 0)]
    adjacent = faced_goal.any(1)
    facing = faced_goal[rows, ori]
    turn = faced_goal.argmax(1)
    action = np.where(adjacent, np.where(facing, np.where(act, INTERACT, STAY), turn), action)
    return np.where(goal.any(1), action, STAY)


@register("script")
class ScriptedPolicy(PolicyNet):
    """A rule-based teammate of a given role (see the module's docstring); no weights."""

    def __init__(self, role: str, p_plan: float = 0.8, n_actions: int = N_ACTIONS):
        super().__init__()
        if role not in ROLES:
            raise ConcordError(f"scripted policy: role {role!r} is not one of {', '.join(ROLES)}")
        if not 0.0 < float(p_plan) <= 1.0:
            raise ConcordError(f"scripted policy: p_plan must be in (0, 1], got {p_plan}")
        if int(n_actions) != N_ACTIONS:
            raise ConcordError(f"scripted policy: plays the {N_ACTIONS} Overcooked actions, got n_actions={n_actions}")
        self.role, self.p_plan, self.n_actions = role, float(p_plan), int(n_actions)
        # logits that give the planned action probability p_plan + (1 - p_plan) / A
        p = self.p_plan
        self._hi = 30.0 if p >= 1.0 else math.log((p + (1 - p) / N_ACTIONS) / ((1 - p) / N_ACTIONS))

    def architecture(self) -> dict[str, Any]:
        return {"class": "script", "role": self.role, "p_plan": self.p_plan, "n_actions": self.n_actions}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "ScriptedPolicy":
        role = _require(arch, "role", str, where)
        p_plan = _require(arch, "p_plan", (int, float), where)
        try:
            return cls(role, p_plan, _require(arch, "n_actions", int, where))
        except ConcordError as exc:
            raise ConcordError(f"{where}: {exc}") from None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = torch.from_numpy(plan(obs.detach().cpu().numpy(), self.role))
        logits = torch.zeros(obs.shape[0], self.n_actions)
        logits[torch.arange(obs.shape[0]), a] = self._hi
        return logits


def scripted_records(layout: str, roles: tuple[str, ...] = ROLES, p_plan: float = 0.8, episodes: int = 64,
                     seed: int = 0) -> list:
    """Zoo records of one scripted teammate per role (ids ``<layout>/script-<role>``), with measured
    statistics: self-play, and the sparse return with every other role as partner."""
    from concordctl.teammates.play import Team, play, self_play
    from concordctl.teammates.store import PolicyRecord

    nets = [ScriptedPolicy(r, p_plan) for r in roles]
    team = Team(nets, ["lossless"] * len(nets))
    records = []
    for i, (role, net) in enumerate(zip(roles, nets)):
        stats = self_play(layout, team, i, episodes=episodes, seed=seed).stats()
        partners = {}
        for j, other in enumerate(roles):
            if j != i:
                res = play(layout, team, np.full(episodes, i), team, np.full(episodes, j), seed=seed)
                partners[f"script-{other}"] = {"mean": float(res.sparse_return.mean()),
                                               "std": float(res.sparse_return.std()), "episodes": episodes}
        stats["partner_sparse_return"] = partners
        records.append(PolicyRecord(
            id=f"{layout}/script-{role}", architecture=net.architecture(), encoding="lossless", params={},
            stats=stats, provenance={"kind": "scripted", "layout": layout, "role": role, "p_plan": p_plan,
                                     "seed": seed, "budget": "scripted", "training_steps": 0}))
    return records
