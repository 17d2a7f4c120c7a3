"""The batched Overcooked engine.

Every game of a batch advances in one vectorised ``step``: the state is a bundle of numpy arrays
with a leading batch axis, and the transition is written with masks and fancy indexing, never a
Python loop over environments.  The only loop is over the two chefs, because the reference resolves
chef 1's interaction before chef 2's (chef 2 sees what chef 1 just did).

The dynamics are those of the PyPI ``overcooked`` package (a maintained fork of overcooked-ai);
with ``dynamics: old`` (the paper's), a pot starts cooking by itself once it holds three
ingredients.  Parity, state for state, reward for reward, event for event and observation for
observation, is checked by ``tests/test_engine_parity.py``.

State layout (``B`` envs, ``N = width * height`` cells, cell index ``x * height + y``):

- players: ``pos [B, 2]`` (cell index), ``ori [B, 2]`` (0 north, 1 south, 2 east, 3 west),
  ``held [B, 2]`` (object code) and the held soup's ``h_n``, ``h_bits``, ``h_tick``;
- cells: ``obj [B, N]`` (object code) with the soup fields ``c_n``, ``c_bits``, ``c_tick``.

Object codes: 0 none, 1 onion, 2 tomato, 3 dish, 4 soup.  A soup keeps the order of its
ingredients as a count ``n`` and a bit mask (bit k set = the k-th ingredient is a tomato), so the
reference's state dicts are reproduced exactly; ``tick`` is the cooking tick (-1 = idle).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from concordctl.errors import ConcordError
from concordctl.envs.overcooked.layouts import Layout, get_layout

# overcooked-ai's action order
NORTH, SOUTH, EAST, WEST, STAY, INTERACT = range(6)
ACTION_NAMES = ("north", "south", "east", "west", "stay", "interact")
DIRECTIONS = ((0, -1), (0, 1), (1, 0), (-1, 0))
NONE, ONION, TOMATO, DISH, SOUP = range(5)
OBJECT_NAMES = (None, "onion", "tomato", "dish", "soup")
_OBJ_CODE = {"onion": ONION, "tomato": TOMATO, "dish": DISH, "soup": SOUP}
TERRAIN_CODES = {" ": 0, "X": 1, "O": 2, "T": 3, "P": 4, "D": 5, "S": 6}
_FLOOR, _COUNTER, _ONION_D, _TOMATO_D, _POT, _DISH_D, _SERVE = range(7)

# The reference's ``event_infos`` names, in its EVENT_TYPES order.
EVENT_NAMES = (
    "tomato_pickup", "useful_tomato_pickup", "tomato_drop", "useful_tomato_drop", "potting_tomato",
    "onion_pickup", "useful_onion_pickup", "onion_drop", "useful_onion_drop", "potting_onion",
    "dish_pickup", "useful_dish_pickup", "dish_drop", "useful_dish_drop",
    "soup_pickup", "soup_delivery", "soup_drop",
    "optimal_onion_potting", "optimal_tomato_potting", "viable_onion_potting", "viable_tomato_potting",
    "catastrophic_onion_potting", "catastrophic_tomato_potting", "useless_onion_potting",
    "useless_tomato_potting",
)
EV = {name: i for i, name in enumerate(EVENT_NAMES)}

# HSP-style events (Yu et al. 2023), from which hidden rewards are built.  The first 13 of FACTS 2
# plus the tomato variants and the movement / idle-interaction counters of the HSP code.
HSP_EVENT_NAMES = (
    "put_onion_on_X", "put_tomato_on_X", "put_dish_on_X", "put_soup_on_X",
    "pickup_onion_from_X", "pickup_onion_from_O", "pickup_tomato_from_X", "pickup_tomato_from_T",
    "pickup_dish_from_X", "pickup_dish_from_D", "pickup_soup_from_X",
    "USEFUL_DISH_PICKUP", "SOUP_PICKUP", "PLACEMENT_IN_POT", "delivery",
    "STAY", "MOVEMENT", "IDLE_INTERACT_X", "IDLE_INTERACT_EMPTY",
)
HSP = {name: i for i, name in enumerate(HSP_EVENT_NAMES)}
# HSP's old-format list of 13 events, in its order (FACTS 2)
HSP_OLD_EVENT_NAMES = (
    "put_onion_on_X", "put_dish_on_X", "put_soup_on_X", "pickup_onion_from_X", "pickup_onion_from_O",
    "pickup_dish_from_X", "pickup_dish_from_D", "pickup_soup_from_X", "USEFUL_DISH_PICKUP",
    "SOUP_PICKUP", "PLACEMENT_IN_POT", "delivery", "STAY",
)

DEFAULT_SHAPING = {"placement_in_pot": 3.0, "dish_pickup": 3.0, "soup_pickup": 5.0}

LOSSLESS_CHANNELS = (
    "player_self_loc", "player_other_loc",
    "self_orientation_north", "self_orientation_south", "self_orientation_east", "self_orientation_west",
    "other_orientation_north", "other_orientation_south", "other_orientation_east", "other_orientation_west",
    "pot_loc", "counter_loc", "onion_disp_loc", "tomato_disp_loc", "dish_disp_loc", "serve_loc",
    "onions_in_pot", "tomatoes_in_pot", "onions_in_soup", "tomatoes_in_soup",
    "soup_cook_time_remaining", "soup_done", "dishes", "onions", "tomatoes", "urgency",
)
LOSSLESS20_CHANNELS = LOSSLESS_CHANNELS[:10] + (
    "pot_loc", "counter_loc", "onion_disp_loc", "dish_disp_loc", "serve_loc",
    "onions_in_pot", "onions_cook_time", "onion_soup_loc", "dishes", "onions",
)
ENCODINGS = ("lossless", "lossless20")
_POPCOUNT = np.array([0, 1, 1, 2, 1, 2, 2, 3], dtype=np.int64)


def _recipe_key(n: np.ndarray, bits: np.ndarray) -> np.ndarray:
    """Index into the 16-entry recipe tables: 4 * onions + tomatoes."""
    n = n.astype(np.int64)
    tom = _POPCOUNT[bits & 7]
    return (n - tom) * 4 + tom


def _ingredients(n: int, bits: int) -> list[str]:
    return ["tomato" if (bits >> k) & 1 else "onion" for k in range(n)]


class OvercookedVecEnv:
    """``num_envs`` Overcooked games stepped together.

    Parameters
    ----------
    layout: a built-in layout name or alias, a path to a layout file, or a :class:`Layout`.
    num_envs: number of games in the batch.
    horizon: episode length; an env is done when its timestep reaches it, and is reset in the same
        ``step`` (its returned observation is the new episode's first) unless ``auto_reset=False``.
    seed: seeds the generator used for random start positions.
    obs: the encoding that ``reset``/``step`` return (``"lossless"``, ``"lossless20"``, or ``None``
        for no observation, e.g. when the caller encodes itself).
    shaping: weights of the shaped reward, keys ``placement_in_pot``, ``dish_pickup``,
        ``soup_pickup`` (default 3 / 3 / 5).
    random_start: start each episode with the chefs at random free cells of their own connected
        region instead of the layout's start tiles.
    obs_dtype: dtype of the observation arrays.
    """

    num_agents = 2
    num_actions = 6

    def __init__(self, layout: str | Layout, num_envs: int = 1, horizon: int = 400, seed: int = 0,
                 obs: str | None = "lossless", shaping: dict[str, float] | None = None,
                 random_start: bool = False, auto_reset: bool = True, obs_dtype: Any = np.int16):
        self.layout = get_layout(layout)
        if int(num_envs) < 1:
            raise ConcordError(f"num_envs must be a positive integer, got {num_envs}")
        if int(horizon) < 1:
            raise ConcordError(f"horizon must be a positive integer, got {horizon}")
        if obs is not None and obs not in ENCODINGS:
            raise ConcordError(f"unknown observation encoding {obs!r}; allowed: {', '.join(ENCODINGS)} or None")
        self.num_envs = int(num_envs)
        self.horizon = int(horizon)
        self.obs_kind = obs
        self.obs_dtype = np.dtype(obs_dtype)
        self.random_start = bool(random_start)
        self.auto_reset = bool(auto_reset)
        self.shaping = dict(DEFAULT_SHAPING)
        for k, v in (shaping or {}).items():
            if k not in DEFAULT_SHAPING:
                raise ConcordError(f"unknown shaping weight {k!r}; allowed: {', '.join(DEFAULT_SHAPING)}")
            self.shaping[k] = float(v)
        self.rng = np.random.default_rng(seed)
        self._build_tables()
        self._alloc()
        self._arange = np.arange(self.num_envs)
        self.reset()

    # ------------------------------------------------------------------ static tables
    def _build_tables(self) -> None:
        lay = self.layout
        W, H = lay.width, lay.height
        self.width, self.height, self.n_cells = W, H, W * H
        terr = np.zeros(self.n_cells, dtype=np.int8)
        for y, row in enumerate(lay.terrain):
            for x, ch in enumerate(row):
                terr[x * H + y] = TERRAIN_CODES[ch]
        self.terrain = terr
        self.walkable = terr == _FLOOR
        cells = np.arange(self.n_cells)
        xs, ys = cells // H, cells % H
        nb = np.empty((self.n_cells, 4), dtype=np.int64)
        for d, (dx, dy) in enumerate(DIRECTIONS):
            nx, ny = xs + dx, ys + dy
            inside = (nx >= 0) & (nx < W) & (ny >= 0) & (ny < H)
            nb[:, d] = np.where(inside, np.clip(nx, 0, W - 1) * H + np.clip(ny, 0, H - 1), cells)
        self.neighbor = nb  # facing cell for each orientation
        # target cell of each action (stay/interact: stay put); blocked moves stay put
        mv = np.repeat(cells[:, None], 6, axis=1)
        mv[:, :4] = np.where(self.walkable[nb], nb, cells[:, None])
        self.move_target = mv
        self.pot_cells = np.flatnonzero(terr == _POT)
        self.counter_cells = np.flatnonzero(terr == _COUNTER)
        self.is_counter = terr == _COUNTER
        self.is_pot = terr == _POT
        starts = lay.start_positions
        self.start_cells = np.array([x * H + y for x, y in starts], dtype=np.int64)
        # recipe tables indexed by 4 * onions + tomatoes (entries with more than 3 unused)
        self.recipe_time = np.full(16, lay.cook_time, dtype=np.int64)
        self.delivery_value = np.zeros(16, dtype=np.float64)
        for no in range(4):
            for nt in range(4 - no):
                if no + nt == 0:
                    continue
                ing = ("onion",) * no + ("tomato",) * nt
                self.recipe_time[no * 4 + nt] = lay.recipe_time(ing)
                self.delivery_value[no * 4 + nt] = lay.delivery_value(ing)
        # best delivery value reachable by adding ingredients (the reference's optimal recipe)
        best = np.zeros(16, dtype=np.float64)
        for no in range(4):
            for nt in range(4 - no):
                vals = [self.delivery_value[a * 4 + b] for a in range(no, 4) for b in range(nt, 4 - a)
                        if a + b > 0]
                best[no * 4 + nt] = max([0.0] + vals)
        self.best_value = best
        # static encoding channels
        self._static26 = np.zeros((self.n_cells, 6), dtype=self.obs_dtype)
        for ch, code in enumerate((_POT, _COUNTER, _ONION_D, _TOMATO_D, _DISH_D, _SERVE)):
            self._static26[:, ch] = terr == code
        self._static20 = self._static26[:, [0, 1, 2, 4, 5]].copy()
        # connected floor regions, for random starts
        comp = -np.ones(self.n_cells, dtype=np.int64)
        for c in cells[self.walkable]:
            if comp[c] >= 0:
                continue
            stack, comp[c] = [c], c
            while stack:
                u = stack.pop()
                for v in nb[u]:
                    if self.walkable[v] and comp[v] < 0:
                        comp[v] = c
                        stack.append(v)
        self.region_cells = [np.flatnonzero(comp == comp[s]) for s in self.start_cells]

    def _alloc(self) -> None:
        B, N = self.num_envs, self.n_cells
        self.pos = np.zeros((B, 2), dtype=np.int64)
        self.ori = np.zeros((B, 2), dtype=np.int64)
        self.held = np.zeros((B, 2), dtype=np.int8)
        self.h_n = np.zeros((B, 2), dtype=np.int8)
        self.h_bits = np.zeros((B, 2), dtype=np.int8)
        self.h_tick = np.full((B, 2), -1, dtype=np.int32)
        self.obj = np.zeros((B, N), dtype=np.int8)
        self.c_n = np.zeros((B, N), dtype=np.int8)
        self.c_bits = np.zeros((B, N), dtype=np.int8)
        self.c_tick = np.full((B, N), -1, dtype=np.int32)
        self.timestep = np.zeros(B, dtype=np.int64)
        self.ep_sparse = np.zeros(B, dtype=np.float64)
        self.ep_sparse_agent = np.zeros((B, 2), dtype=np.float64)
        self.ep_shaped = np.zeros((B, 2), dtype=np.float64)
        self.ep_events = np.zeros((B, 2, len(EVENT_NAMES)), dtype=np.int32)
        self.ep_hsp = np.zeros((B, 2, len(HSP_EVENT_NAMES)), dtype=np.int32)

    # ------------------------------------------------------------------ reset
    def _clear(self, idx: np.ndarray) -> None:
        """Empty the kitchen and the hands of envs ``idx`` and restart their episode statistics."""
        self.obj[idx] = NONE
        self.c_n[idx] = 0
        self.c_bits[idx] = 0
        self.c_tick[idx] = -1
        self.held[idx] = NONE
        self.h_n[idx] = 0
        self.h_bits[idx] = 0
        self.h_tick[idx] = -1
        self.ori[idx] = NORTH
        self.timestep[idx] = 0
        self.ep_sparse[idx] = 0
        self.ep_sparse_agent[idx] = 0
        self.ep_shaped[idx] = 0
        self.ep_events[idx] = 0
        self.ep_hsp[idx] = 0

    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        self._clear(idx)
        if self.random_start:
            p0 = self.region_cells[0][self.rng.integers(len(self.region_cells[0]), size=idx.size)]
            p1 = self.region_cells[1][self.rng.integers(len(self.region_cells[1]), size=idx.size)]
            clash = p1 == p0
            while clash.any():
                p1[clash] = self.region_cells[1][self.rng.integers(len(self.region_cells[1]), size=int(clash.sum()))]
                clash = p1 == p0
            self.pos[idx, 0], self.pos[idx, 1] = p0, p1
        else:
            self.pos[idx] = self.start_cells

    def reset(self, seed: int | None = None) -> np.ndarray | None:
        """Reset every env to its start state; returns the observations (or None if ``obs=None``)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(self._arange)
        return self._observe()

    def _observe(self) -> np.ndarray | None:
        return None if self.obs_kind is None else self.encode(self.obs_kind)

    # ------------------------------------------------------------------ step
    def _soup_ready(self, n: np.ndarray, bits: np.ndarray, tick: np.ndarray) -> np.ndarray:
        return (tick >= 0) & (tick >= self.recipe_time[_recipe_key(n, bits)])

    def step(self, actions: np.ndarray):
        """Advance every env by one joint action ``actions [num_envs, 2]`` (ints 0..5).

        Returns ``(obs, reward, done, info)``: the sparse reward per env, ``done`` per env, and
        ``info`` with ``sparse_reward_by_agent [B, 2]``, ``shaped_reward_by_agent [B, 2]`` (the
        configured weights), ``events [B, 2, 25]`` (the reference's ``event_infos``, names in
        :data:`EVENT_NAMES`), ``hsp_events [B, 2, 19]`` (:data:`HSP_EVENT_NAMES`), and, when an
        env finished its episode, ``episode``: a dict of arrays over those envs (``env_ids``,
        ``sparse_return``, ``sparse_return_by_agent``, ``shaped_return_by_agent``,
        ``event_counts``, ``hsp_event_counts``, ``length``).
        """
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, 2):
            raise ConcordError(f"actions must have shape ({self.num_envs}, 2), got {acts.shape}")
        acts = acts.astype(np.int64, copy=False)
        if acts.min() < 0 or acts.max() > 5:
            raise ConcordError("actions must be integers in 0..5 (north, south, east, west, stay, interact)")
        B = self.num_envs
        ar = self._arange
        events = np.zeros((B, 2, len(EVENT_NAMES)), dtype=bool)
        hsp = np.zeros((B, 2, len(HSP_EVENT_NAMES)), dtype=bool)
        sparse = np.zeros((B, 2), dtype=np.float64)
        shaped = np.zeros((B, 2), dtype=np.float64)

        # pot summary before any interaction (the reference computes it once per step)
        pobj = self.obj[:, self.pot_cells]
        psoup = pobj == SOUP
        pn, pbits, ptick = self.c_n[:, self.pot_cells], self.c_bits[:, self.pot_cells], self.c_tick[:, self.pot_cells]
        pidle = ptick < 0
        pready = psoup & self._soup_ready(pn, pbits, ptick)
        pcooking = psoup & ~pidle & ~pready
        ppartial = psoup & pidle & (pn >= 1) & (pn <= 2)
        pfull = pready | pcooking | (psoup & pidle & (pn == 3))
        n_nonempty = (pready | pcooking | ppartial).sum(1)
        all_full = pfull.sum(1) == len(self.pot_cells)
        no_full = ~pfull.any(1)

        interact = acts == INTERACT
        hsp[:, :, HSP["STAY"]] = acts == STAY
        hsp[:, :, HSP["MOVEMENT"]] = acts < 4
        new_dyn = self.layout.dynamics == "new"
        for p in (0, 1):
            q = 1 - p
            act = interact[:, p]
            if not act.any():
                continue
            f = self.neighbor[self.pos[:, p], self.ori[:, p]]
            terr = self.terrain[f]
            held = self.held[:, p]
            has = held != NONE
            fobj = self.obj[ar, f]
            other = self.held[:, q]
            ev, hs = events[:, p], hsp[:, p]

            # counter: drop or pick up
            on_x = act & (terr == _COUNTER)
            drop = on_x & has & (fobj == NONE)
            pick = on_x & ~has & (fobj != NONE)
            hs[:, HSP["IDLE_INTERACT_X"]] = on_x & ~drop & ~pick
            if drop.any() or pick.any():
                dishes_on_counters = (self.obj[:, self.counter_cells] == DISH).sum(1)
                player_dishes = (self.held == DISH).sum(1)
                ingr_drop_useful = all_full & (other != DISH)
                ingr_pick_useful = ~(all_full & (other != DISH))
                dish_useful = (dishes_on_counters == 0) & (player_dishes < n_nonempty)
                for code, name in ((ONION, "onion"), (TOMATO, "tomato"), (DISH, "dish"), (SOUP, "soup")):
                    d = drop & (held == code)
                    k = pick & (fobj == code)
                    ev[:, EV[f"{name}_drop"]] |= d
                    ev[:, EV[f"{name}_pickup"]] |= k
                    hs[:, HSP[f"put_{name}_on_X"]] = d
                    hs[:, HSP[f"pickup_{name}_from_X"]] = k
                    if code in (ONION, TOMATO):
                        ev[:, EV[f"useful_{name}_drop"]] |= d & ingr_drop_useful
                        ev[:, EV[f"useful_{name}_pickup"]] |= k & ingr_pick_useful
                    elif code == DISH:
                        ev[:, EV["useful_dish_drop"]] |= d & no_full & (other != ONION)
                        ev[:, EV["useful_dish_pickup"]] |= k & dish_useful
                di, pi = np.flatnonzero(drop), np.flatnonzero(pick)
                fd, fp = f[di], f[pi]
                self.obj[di, fd] = held[di]
                self.c_n[di, fd], self.c_bits[di, fd] = self.h_n[di, p], self.h_bits[di, p]
                self.c_tick[di, fd] = self.h_tick[di, p]
                self.held[di, p] = NONE
                self.held[pi, p] = self.obj[pi, fp]
                self.h_n[pi, p], self.h_bits[pi, p] = self.c_n[pi, fp], self.c_bits[pi, fp]
                self.h_tick[pi, p] = self.c_tick[pi, fp]
                self.obj[pi, fp] = NONE
                self.c_n[pi, fp], self.c_bits[pi, fp], self.c_tick[pi, fp] = 0, 0, -1
                self.h_n[di, p], self.h_bits[di, p], self.h_tick[di, p] = 0, 0, -1

            # dispensers
            onion_d = act & (terr == _ONION_D) & ~has
            tomato_d = act & (terr == _TOMATO_D) & ~has
            dish_d = act & (terr == _DISH_D) & ~has
            if onion_d.any():
                ev[:, EV["onion_pickup"]] |= onion_d
                ev[:, EV["useful_onion_pickup"]] |= onion_d & ~(all_full & (other != DISH))
                hs[:, HSP["pickup_onion_from_O"]] = onion_d
                self.held[onion_d, p] = ONION
            if tomato_d.any():  # the reference logs no event for a tomato from the dispenser
                hs[:, HSP["pickup_tomato_from_T"]] = tomato_d
                self.held[tomato_d, p] = TOMATO
            if dish_d.any():
                dishes_on_counters = (self.obj[:, self.counter_cells] == DISH).sum(1)
                player_dishes = (self.held == DISH).sum(1)
                useful = dish_d & (dishes_on_counters == 0) & (player_dishes < n_nonempty)
                ev[:, EV["dish_pickup"]] |= dish_d
                ev[:, EV["useful_dish_pickup"]] |= useful
                hs[:, HSP["pickup_dish_from_D"]] = dish_d
                hs[:, HSP["USEFUL_DISH_PICKUP"]] = useful
                shaped[:, p] += useful * self.shaping["dish_pickup"]
                self.held[dish_d, p] = DISH

            # pots
            on_pot = act & (terr == _POT)
            if on_pot.any():
                fn, fbits, ftick = self.c_n[ar, f], self.c_bits[ar, f], self.c_tick[ar, f]
                is_soup = fobj == SOUP
                idle = ftick < 0
                if new_dyn:  # an empty-handed interaction starts cooking
                    start = on_pot & ~has & is_soup & idle & (fn > 0)
                    si = np.flatnonzero(start)
                    self.c_tick[si, f[si]] = 0
                ready = is_soup & self._soup_ready(fn, fbits, ftick)
                take = on_pot & (held == DISH) & ready
                if take.any():
                    ev[:, EV["soup_pickup"]] |= take
                    hs[:, HSP["SOUP_PICKUP"]] = take
                    shaped[:, p] += take * self.shaping["soup_pickup"]
                    ti = np.flatnonzero(take)
                    ft = f[ti]
                    self.held[ti, p] = SOUP
                    self.h_n[ti, p], self.h_bits[ti, p], self.h_tick[ti, p] = fn[ti], fbits[ti], ftick[ti]
                    self.obj[ti, ft] = NONE
                    self.c_n[ti, ft], self.c_bits[ti, ft], self.c_tick[ti, ft] = 0, 0, -1
                ingr = (held == ONION) | (held == TOMATO)
                # an empty pot gets an empty soup, then the ingredient goes in if the soup is not full
                fn_eff = np.where(is_soup, fn, 0)
                fbits_eff = np.where(is_soup, fbits, 0)
                idle_eff = np.where(is_soup, idle, True)
                put = on_pot & ingr & idle_eff & (fn_eff < 3)
                made = on_pot & ingr & ~is_soup
                if made.any():
                    mi = np.flatnonzero(made)
                    self.obj[mi, f[mi]] = SOUP
                    self.c_n[mi, f[mi]], self.c_bits[mi, f[mi]], self.c_tick[mi, f[mi]] = 0, 0, -1
                if put.any():
                    new_n = np.where(put, fn_eff + 1, fn_eff)
                    new_bits = np.where(put, fbits_eff | ((held == TOMATO).astype(np.int8) << fn_eff.astype(np.int8)),
                                        fbits_eff)
                    old_val = self.best_value[_recipe_key(fn_eff, fbits_eff)]
                    new_val = self.best_value[_recipe_key(new_n, new_bits)]
                    shaped[:, p] += put * self.shaping["placement_in_pot"]
                    hs[:, HSP["PLACEMENT_IN_POT"]] = put
                    for code, name in ((ONION, "onion"), (TOMATO, "tomato")):
                        m = put & (held == code)
                        ev[:, EV[f"potting_{name}"]] |= m
                        ev[:, EV[f"optimal_{name}_potting"]] |= m & (old_val == new_val)
                        ev[:, EV[f"viable_{name}_potting"]] |= m & (new_val > 0)
                        ev[:, EV[f"catastrophic_{name}_potting"]] |= m & (old_val > 0) & (new_val == 0)
                        ev[:, EV[f"useless_{name}_potting"]] |= m & (old_val == 0)
                    ui = np.flatnonzero(put)
                    fu = f[ui]
                    self.c_n[ui, fu] = new_n[ui]
                    self.c_bits[ui, fu] = new_bits[ui]
                    self.held[ui, p] = NONE

            # serving
            serve = act & (terr == _SERVE) & (held == SOUP)
            if serve.any():
                si = np.flatnonzero(serve)
                value = self.delivery_value[_recipe_key(self.h_n[si, p], self.h_bits[si, p])]
                sparse[si, p] += value
                ev[:, EV["soup_delivery"]] |= serve
                hs[:, HSP["delivery"]] = serve
                self.held[si, p] = NONE
                self.h_n[si, p], self.h_bits[si, p], self.h_tick[si, p] = 0, 0, -1

            # an interaction that matched no branch of the reference's if/elif chain
            matched = on_x | onion_d | tomato_d | dish_d | (act & (terr == _POT) & has) | (
                act & (terr == _SERVE) & has)
            if not new_dyn:
                hs[:, HSP["IDLE_INTERACT_EMPTY"]] = act & ~matched
            else:
                hs[:, HSP["IDLE_INTERACT_EMPTY"]] = act & ~matched & ~(terr == _POT)

        # movement: both chefs move at once; a clash (same cell, or a swap) keeps both in place
        old = self.pos
        target = self.move_target[old, acts]
        clash = (target[:, 0] == target[:, 1]) | ((target[:, 0] == old[:, 1]) & (target[:, 1] == old[:, 0]))
        self.pos = np.where(clash[:, None], old, target)
        self.ori = np.where(acts < 4, acts, self.ori)

        # environment effects: full pots start cooking (old dynamics), cooking soups tick
        soup = self.obj == SOUP
        if not new_dyn:
            begin = soup & (self.c_tick < 0) & (self.c_n == 3)
            self.c_tick[begin] = 0
        cooking = soup & (self.c_tick >= 0) & (self.c_tick < self.recipe_time[_recipe_key(self.c_n, self.c_bits)])
        self.c_tick += cooking
        self.timestep += 1

        reward = sparse.sum(1)
        shaped_total = shaped
        self.ep_sparse += reward
        self.ep_sparse_agent += sparse
        self.ep_shaped += shaped_total
        self.ep_events += events
        self.ep_hsp += hsp
        done = self.timestep >= self.horizon
        info: dict[str, Any] = {
            "sparse_reward_by_agent": sparse,
            "shaped_reward_by_agent": shaped_total,
            "events": events,
            "hsp_events": hsp,
        }
        if done.any():
            ids = np.flatnonzero(done)
            info["episode"] = {
                "env_ids": ids,
                "sparse_return": self.ep_sparse[ids].copy(),
                "sparse_return_by_agent": self.ep_sparse_agent[ids].copy(),
                "shaped_return_by_agent": self.ep_shaped[ids].copy(),
                "event_counts": self.ep_events[ids].copy(),
                "hsp_event_counts": self.ep_hsp[ids].copy(),
                "length": self.timestep[ids].copy(),
            }
            if self.auto_reset:
                self._reset_envs(ids)
        return self._observe(), reward, done, info

    def event_infos(self, events: np.ndarray) -> dict[str, np.ndarray]:
        """The step's events as the reference's ``event_infos`` dict: name -> bool array [B, 2]."""
        return {name: events[:, :, i] for i, name in enumerate(EVENT_NAMES)}

    # ------------------------------------------------------------------ encodings
    def encode(self, kind: str = "lossless") -> np.ndarray:
        """Observations of every env for both chefs' points of view: ``[B, 2, W, H, C]``.

        ``lossless`` equals the reference's ``lossless_state_encoding`` (26 channels, the
        observing chef's layers first); ``lossless20`` is HSP's old-format 20-channel encoding
        for onion-only layouts, whose cook-time channel holds the soup's cooking ticks.
        """
        if kind not in ENCODINGS:
            raise ConcordError(f"unknown encoding {kind!r}; allowed: {', '.join(ENCODINGS)}")
        B, N = self.num_envs, self.n_cells
        C = 26 if kind == "lossless" else 20
        if kind == "lossless20" and self.layout.has_tomatoes:
            raise ConcordError(f"layout {self.layout.name!r} has tomatoes; the 20-channel old-format "
                               "encoding covers onion-only layouts, use 'lossless'")
        out = np.zeros((B, 2, N, C), dtype=self.obs_dtype)
        ar = self._arange
        for view in (0, 1):
            for slot, who in ((0, view), (1, 1 - view)):
                out[ar, view, self.pos[:, who], slot] = 1
                out[ar, view, self.pos[:, who], 2 + 4 * slot + self.ori[:, who]] = 1
        # objects on cells and in hands
        soup = self.obj == SOUP
        tom = _POPCOUNT[self.c_bits & 7]
        n_on = (self.c_n - tom) * soup
        n_to = tom * soup
        pot_soup = soup & self.is_pot
        idle = self.c_tick < 0
        hsoup = self.held == SOUP
        htom = _POPCOUNT[self.h_bits & 7]
        if kind == "lossless":
            out[:, :, :, 10:16] = self._static26
            ch = np.zeros((B, N, 9), dtype=self.obs_dtype)
            in_pot_idle = pot_soup & idle
            in_pot_cook = pot_soup & ~idle
            loose = soup & ~self.is_pot
            ch[:, :, 0] = n_on * in_pot_idle
            ch[:, :, 1] = n_to * in_pot_idle
            ch[:, :, 2] = n_on * (in_pot_cook | loose)
            ch[:, :, 3] = n_to * (in_pot_cook | loose)
            remaining = self.recipe_time[_recipe_key(self.c_n, self.c_bits)] - self.c_tick
            ch[:, :, 4] = remaining * in_pot_cook
            ch[:, :, 5] = (in_pot_cook & (remaining <= 0)) | loose
            ch[:, :, 6] = self.obj == DISH
            ch[:, :, 7] = self.obj == ONION
            ch[:, :, 8] = self.obj == TOMATO
            for who in (0, 1):
                cell = self.pos[:, who]
                h = self.held[:, who]
                hs_ = hsoup[:, who]
                ch[ar, cell, 2] += (self.h_n[:, who] - htom[:, who]) * hs_
                ch[ar, cell, 3] += htom[:, who] * hs_
                ch[ar, cell, 5] += hs_
                ch[ar, cell, 6] += h == DISH
                ch[ar, cell, 7] += h == ONION
                ch[ar, cell, 8] += h == TOMATO
            out[:, :, :, 16:25] = ch[:, None]
            urgent = (self.horizon - self.timestep) < 40
            out[urgent, :, :, 25] = 1
        else:
            out[:, :, :, 10:15] = self._static20
            ch = np.zeros((B, N, 5), dtype=self.obs_dtype)
            ch[:, :, 0] = self.c_n * pot_soup
            ch[:, :, 1] = np.maximum(self.c_tick, 0) * pot_soup
            ch[:, :, 2] = soup & ~self.is_pot
            ch[:, :, 3] = self.obj == DISH
            ch[:, :, 4] = self.obj == ONION
            for who in (0, 1):
                cell = self.pos[:, who]
                h = self.held[:, who]
                ch[ar, cell, 2] += hsoup[:, who]
                ch[ar, cell, 3] += h == DISH
                ch[ar, cell, 4] += h == ONION
            out[:, :, :, 15:20] = ch[:, None]
        return out.reshape(B, 2, self.width, self.height, C)

    # ------------------------------------------------------------------ state dicts
    def _pos_xy(self, cell: int) -> tuple[int, int]:
        return (int(cell) // self.height, int(cell) % self.height)

    def _object_dict(self, code: int, xy: tuple[int, int], n: int, bits: int, tick: int) -> dict:
        name = OBJECT_NAMES[code]
        if code != SOUP:
            return {"name": name, "position": xy}
        ingredients = _ingredients(n, bits)
        idle = tick < 0
        time = int(self.recipe_time[_recipe_key(np.array(n), np.array(bits))])
        ready = (not idle) and tick >= time
        return {
            "name": "soup", "position": xy,
            "_ingredients": [{"name": i, "position": xy} for i in ingredients],
            "cooking_tick": int(tick), "is_cooking": (not idle) and not ready, "is_ready": bool(ready),
            "is_idle": bool(idle), "cook_time": -1 if idle else time, "_cooking_tick": int(tick),
        }

    def _orders_dicts(self, orders) -> list[dict]:
        def recipe_int(o):  # the reference sorts recipes by this integer
            no, nt = o.count("onion"), o.count("tomato")
            enc = no + 4 * nt
            return int(bool(no * nt)) * enc * 16 + enc
        return [{"ingredients": tuple(o)} for o in sorted(orders, key=recipe_int)]

    def get_state_dicts(self) -> list[dict]:
        """Every env's state in the format of the reference's ``OvercookedState.to_dict()``.

        Objects are listed in order of position (the reference lists them in insertion order).
        """
        all_orders = self._orders_dicts(self.layout.orders)
        bonus = self._orders_dicts(self.layout.bonus_orders)
        out = []
        for b in range(self.num_envs):
            players = []
            for p in (0, 1):
                xy = self._pos_xy(self.pos[b, p])
                code = int(self.held[b, p])
                held = None if code == NONE else self._object_dict(
                    code, xy, int(self.h_n[b, p]), int(self.h_bits[b, p]), int(self.h_tick[b, p]))
                players.append({"position": xy, "orientation": DIRECTIONS[int(self.ori[b, p])],
                                "held_object": held})
            objects = []
            for c in np.flatnonzero(self.obj[b]):
                xy = self._pos_xy(c)
                objects.append(self._object_dict(int(self.obj[b, c]), xy, int(self.c_n[b, c]),
                                                 int(self.c_bits[b, c]), int(self.c_tick[b, c])))
            objects.sort(key=lambda o: o["position"])
            out.append({"players": players, "objects": objects, "bonus_orders": bonus,
                        "all_orders": [dict(o) for o in all_orders], "timestep": int(self.timestep[b])})
        return out

    def _parse_object(self, o: Any, where: str) -> tuple[int, tuple[int, int], int, int, int]:
        if not isinstance(o, dict) or o.get("name") not in _OBJ_CODE:
            raise ConcordError(f"{where}: expected an object dict with name onion, tomato, dish or soup, got {o!r}")
        code = _OBJ_CODE[o["name"]]
        try:
            xy = (int(o["position"][0]), int(o["position"][1]))
        except (KeyError, TypeError, IndexError, ValueError):
            raise ConcordError(f"{where}: object without a valid 'position'") from None
        n = bits = 0
        tick = -1
        if code == SOUP:
            if "_ingredients" in o:
                names = [i["name"] if isinstance(i, dict) else i for i in o["_ingredients"]]
                tick = int(o.get("cooking_tick", o.get("_cooking_tick", -1)))
            elif "state" in o:  # legacy [type, n, cook_time]
                kind, count, t = o["state"]
                names = [kind] * int(count)
                tick = -1 if int(t) == 0 else int(t)
                if int(t) >= 20:
                    tick = int(self.recipe_time[_recipe_key(np.array(len(names)),
                                                            np.array(7 if kind == "tomato" else 0))])
            else:
                raise ConcordError(f"{where}: soup needs '_ingredients' (or the legacy 'state')")
            if len(names) > 3 or any(i not in ("onion", "tomato") for i in names):
                raise ConcordError(f"{where}: a soup holds at most 3 ingredients, each onion or tomato")
            n = len(names)
            bits = sum(1 << k for k, i in enumerate(names) if i == "tomato")
        return code, xy, n, bits, tick

    def _cell(self, xy: tuple[int, int], where: str) -> int:
        x, y = xy
        if not (0 <= x < self.width and 0 <= y < self.height):
            raise ConcordError(f"{where}: position {xy} is outside the {self.width}x{self.height} grid")
        return x * self.height + y

    def set_state_dicts(self, dicts: list[dict]) -> np.ndarray | None:
        """Load one state dict per env (the reference's ``to_dict`` format, or the 2019 data's
        legacy format).  Episode statistics of those envs restart.  Returns the observations."""
        if len(dicts) != self.num_envs:
            raise ConcordError(f"set_state_dicts needs {self.num_envs} states, got {len(dicts)}")
        self._clear(self._arange)
        for b, d in enumerate(dicts):
            where = f"state {b}"
            players = d.get("players") if isinstance(d, dict) else None
            if not isinstance(players, (list, tuple)) or len(players) != 2:
                raise ConcordError(f"{where}: 'players' must list two chefs")
            for p, pl in enumerate(players):
                cell = self._cell(tuple(pl["position"]), f"{where}, player {p}")
                if not self.walkable[cell]:
                    raise ConcordError(f"{where}, player {p}: position {tuple(pl['position'])} is not a floor tile")
                ori = tuple(pl["orientation"])
                if ori not in DIRECTIONS:
                    raise ConcordError(f"{where}, player {p}: orientation {ori} is not one of {DIRECTIONS}")
                self.pos[b, p], self.ori[b, p] = cell, DIRECTIONS.index(ori)
                ho = pl.get("held_object")
                if ho is not None:
                    code, _, n, bits, tick = self._parse_object(ho, f"{where}, player {p} held_object")
                    self.held[b, p], self.h_n[b, p], self.h_bits[b, p], self.h_tick[b, p] = code, n, bits, tick
            if self.pos[b, 0] == self.pos[b, 1]:
                raise ConcordError(f"{where}: both chefs stand on the same tile")
            objects = d.get("objects", [])
            if isinstance(objects, dict):  # legacy {"x,y": obj}
                objects = list(objects.values())
            for i, o in enumerate(objects):
                code, xy, n, bits, tick = self._parse_object(o, f"{where}, objects[{i}]")
                cell = self._cell(xy, f"{where}, objects[{i}]")
                if self.walkable[cell]:
                    raise ConcordError(f"{where}, objects[{i}]: object on floor tile {xy}; objects lie on counters or pots")
                if self.obj[b, cell] != NONE:
                    raise ConcordError(f"{where}, objects[{i}]: two objects at {xy}")
                self.obj[b, cell], self.c_n[b, cell], self.c_bits[b, cell], self.c_tick[b, cell] = code, n, bits, tick
            self.timestep[b] = int(d.get("timestep", 0))
        return self._observe()

    # ------------------------------------------------------------------ helpers
    def render_text(self, b: int = 0) -> str:
        """A plain-text picture of env ``b`` (chefs as 1/2 with their heading)."""
        arrows = "^v><"
        rows = [list(r) for r in self.layout.terrain]
        marks = {ONION: "o", TOMATO: "t", DISH: "d", SOUP: "s"}
        for c in np.flatnonzero(self.obj[b]):
            x, y = self._pos_xy(c)
            rows[y][x] = marks[int(self.obj[b, c])]
        for p in (0, 1):
            x, y = self._pos_xy(self.pos[b, p])
            rows[y][x] = arrows[int(self.ori[b, p])]
        return "\n".join("".join(r) for r in rows)
