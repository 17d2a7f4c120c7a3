"""The batched Overcooked engine.

Every game of a batch advances in one vectorised ``step``: the state is a bundle of numpy arrays
with a leading batch axis, and the transition is written with masks, lookup tables and fancy
indexing, never a Python loop over environments.  The only loop is over the two chefs, because
the reference resolves chef 1's interaction before chef 2's (chef 2 sees what chef 1 just did).

The dynamics are those of the PyPI ``overcooked`` package (a maintained fork of overcooked-ai);
with ``dynamics: old`` (the paper's), a pot starts cooking by itself once it holds three
ingredients.  Parity, state for state, reward for reward, event for event and observation for
observation, is checked by ``tests/test_engine_parity.py``.

State (``B`` envs, ``N = width * height`` cells, cell index ``x * height + y``):

- chefs: ``pos [B, 2]`` (cell index), ``ori [B, 2]`` (0 north, 1 south, 2 east, 3 west) and
  ``hand [B, 2]`` (the word of what they hold);
- cells: ``cell [B, N]`` (the word of what lies there).

A word (int32) packs an object and its cooking tick: bits 0-2 the kind (0 none, 1 onion,
2 tomato, 3 dish, 4 soup), bits 3-4 a soup's number of ingredients, bits 5-7 which of them are
tomatoes (bit k+5 set = the k-th ingredient is a tomato, so the reference's ingredient lists are
reproduced in order), and above bit 8 the cooking tick + 1 (0 = idle, and for everything that is
not a soup).  Moving an object moves its word; a soup cooks by adding 256.  Everything the rules
ask about an object (recipe, cook time, value, what adding an ingredient gives) is a 256-entry
lookup table on the low byte, and what an INTERACT does is a table on (faced terrain, held byte,
faced byte, the faced soup's cooking state) built once from a scalar transcription of the
reference's rules (:meth:`OvercookedVecEnv._interaction_rule`).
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

# HSP-style events (Yu et al. 2023), from which hidden rewards are built: the 13 old-format events
# of FACTS 2, their tomato variants, and the movement / idle-interaction counters of the HSP code.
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

# the packed byte
_PACKED = np.arange(256)
_KIND = (_PACKED & 7).astype(np.uint8)
_NING = (_PACKED >> 3) & 3
_TOMS = np.array([bin(int(b)).count("1") for b in range(8)])[_PACKED >> 5]
# recipe key 4 * onions + tomatoes of a soup (0 for anything else)
_RKEY = np.where(_KIND == SOUP, (_NING - _TOMS) * 4 + _TOMS, 0).astype(np.intp)

_TICK = 256  # a word's tick unit
_INTERACTION_TABLES: dict = {}  # (layout, shaping) -> tabulated interaction rules


def pack(kind: int, ingredients: list[str] | tuple[str, ...] = ()) -> int:
    """The packed byte of an object (``ingredients`` only for soups)."""
    bits = sum(1 << k for k, i in enumerate(ingredients) if i == "tomato")
    return kind | (len(ingredients) << 3) | (bits << 5)


def unpack(byte: int) -> tuple[int, list[str]]:
    """Kind and ingredient list of a packed object."""
    n, bits = (byte >> 3) & 3, (byte >> 5) & 7
    return byte & 7, ["tomato" if (bits >> k) & 1 else "onion" for k in range(n)]


# the bytes play can produce: nothing, onion, tomato, dish, and soups of 0-3 ingredients in any order
VALID_BYTES = [0, ONION, TOMATO, DISH] + [pack(SOUP, [("onion", "tomato")[(b >> k) & 1] for k in range(n)])
                                         for n in range(4) for b in range(1 << n)]
_BYTE_CLASS = np.zeros(256, dtype=np.intp)
_BYTE_CLASS[VALID_BYTES] = np.arange(len(VALID_BYTES))
_NCLASS = len(VALID_BYTES)
# usefulness checks of the reference (log_object_pickup / log_object_drop)
_USE_NONE, _USE_INGR_DROP, _USE_INGR_PICK, _USE_DISH_DROP, _USE_DISH_PICK = range(5)
_N_EV = len(EVENT_NAMES)
_N_FLAGS = _N_EV + len(HSP_EVENT_NAMES)  # event flags: the reference's, then HSP's
_F_STAY, _F_MOVE = _N_EV + HSP["STAY"], _N_EV + HSP["MOVEMENT"]
assert _F_MOVE == _F_STAY + 1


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
    obs_dtype: dtype of the observation arrays (every value is a small non-negative count).
    """

    num_agents = 2
    num_actions = 6

    def __init__(self, layout: str | Layout, num_envs: int = 1, horizon: int = 400, seed: int = 0,
                 obs: str | None = "lossless", shaping: dict[str, float] | None = None,
                 random_start: bool = False, auto_reset: bool = True, obs_dtype: Any = np.uint8):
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
        self._new_dyn = self.layout.dynamics == "new"
        self._loose_soups_cook = False  # set when a loaded state has a soup cooking outside a pot
        self._build_tables()
        self._alloc()
        self._arange = np.arange(self.num_envs)
        # where the chefs' cells are in the [B, 2 views, N] code array: (view 0: chef 0, chef 1; view 1: chef 1, chef 0)
        self._view0 = (self._arange * (2 * self.n_cells))[:, None]  # [B, 1] into code.reshape(-1)
        self._pot_flat = (self._arange * self.n_cells)[:, None] + self.pot_cells  # [B, pots] into cell.reshape(-1)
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
        nb = np.empty((self.n_cells, 4), dtype=np.intp)
        for d, (dx, dy) in enumerate(DIRECTIONS):
            nx, ny = xs + dx, ys + dy
            inside = (nx >= 0) & (nx < W) & (ny >= 0) & (ny < H)
            nb[:, d] = np.where(inside, np.clip(nx, 0, W - 1) * H + np.clip(ny, 0, H - 1), cells)
        self.neighbor = nb  # the faced cell for each heading
        # target cell of each action (stay / interact: stay put); a blocked move stays put
        mv = np.repeat(cells[:, None], 6, axis=1)
        mv[:, :4] = np.where(self.walkable[nb], nb, cells[:, None])
        self.move_target = mv
        self._move_flat = mv.reshape(-1)
        self.pot_cells = np.flatnonzero(terr == _POT)
        self.counter_cells = np.flatnonzero(terr == _COUNTER)
        self.is_counter = terr == _COUNTER
        self.is_pot = terr == _POT
        self.start_cells = np.array([x * H + y for x, y in lay.start_positions], dtype=np.intp)
        # recipe tables indexed by the recipe key 4 * onions + tomatoes
        self.recipe_time = np.full(16, lay.cook_time, dtype=np.int64)
        self.delivery_value = np.zeros(16, dtype=np.float64)
        for no in range(4):
            for nt in range(4 - no):
                if no + nt:
                    ing = ("onion",) * no + ("tomato",) * nt
                    self.recipe_time[no * 4 + nt] = lay.recipe_time(ing)
                    self.delivery_value[no * 4 + nt] = lay.delivery_value(ing)
        # best delivery value reachable by adding ingredients (the reference's "optimal recipe")
        best = np.zeros(16, dtype=np.float64)
        for no in range(4):
            for nt in range(4 - no):
                vals = [self.delivery_value[a * 4 + b] for a in range(no, 4) for b in range(nt, 4 - a) if a + b]
                best[no * 4 + nt] = max([0.0] + vals)
        # the same tables on the packed byte
        self._time = self.recipe_time[_RKEY]
        self._value = self.delivery_value[_RKEY]
        self._best = best[_RKEY]
        self._best[0] = best[0]  # an empty pot: the best of everything
        # what an ingredient (0 onion, 1 tomato) put into a pot holding this byte makes
        add = np.zeros((256, 2), dtype=np.uint8)
        for b in range(256):
            kind, ings = unpack(b)
            if (kind == SOUP and len(ings) < 3) or b == 0:
                add[b, 0] = pack(SOUP, ings + ["onion"])
                add[b, 1] = pack(SOUP, ings + ["tomato"])
        self._add = add
        self._max_time = int(self.recipe_time.max())
        self._build_word_tables()
        self._build_interaction_table()
        # encodings: channel rows per cell code, built on first use (see _encoding_rows)
        S = 36 + 16 * (self._max_time + 1)
        if 7 * S * 9 >= 2**31:
            raise ConcordError(f"layout {lay.name!r}: cook times up to {self._max_time} ticks are too long to encode")
        self._terrain_offset = (terr.astype(np.int32) * S * 9).astype(np.int32)
        self._pot_offset = np.int32(_POT * S * 9)
        self._loose9 = (np.where(_KIND == SOUP, 4 + _RKEY, _KIND) * 9).astype(np.int32)
        self._pot_idle9 = ((20 + _RKEY) * 9).astype(np.int32)
        self._pot_cook9 = ((36 + _RKEY * (self._max_time + 1) + self._time) * 9).astype(np.int32)  # minus 9 * tick
        # the same on whole words (object and tick): what a cell holding this word encodes as
        byte, tick = self._w_byte, self._w_tick
        self._w_loose9 = self._loose9[byte]
        self._w_pot9 = np.where(_KIND[byte] == SOUP, np.where(tick < 0, self._pot_idle9[byte],
                                                            self._pot_cook9[byte] - 9 * tick), 0).astype(np.int32)
        self._rows: dict[str, np.ndarray] = {}
        self._hide_tables: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # see _hsp_hide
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

    def _build_word_tables(self) -> None:
        """Lookup tables on whole words (every object byte with every tick it can have).

        A word is below ``256 * (T + 2)`` (T the longest cook time), so the per-step questions
        "what does this pot hold after cooking", "is it full", "what is its cooking state" are
        one gather each.
        """
        w = np.arange(256 * (self._max_time + 2))
        byte, tick = w & 255, (w >> 8) - 1
        soup = _KIND[byte] == SOUP
        n, time = _NING[byte], self._time[byte]
        self._w_byte, self._w_tick = byte, tick
        # environment effects: a full idle soup starts (old dynamics), a cooking soup ticks
        started = np.where(soup & (tick < 0) & (n == 3), 0, tick) if not self._new_dyn else tick
        cooks = soup & (started >= 0) & (started < time)
        self._next_word = (byte + (started + cooks + 1) * _TICK).astype(np.int32)
        # the reference's pot_states: full = cooking, ready or 3 idle ingredients; non-empty = cooking,
        # ready or 1-2 idle ingredients
        idle_n = np.where(soup & (tick < 0), n, 0)
        full = (soup & (tick >= 0)) | (idle_n == 3)
        nonempty = (soup & (tick >= 0)) | (idle_n == 1) | (idle_n == 2)
        self._w_pot_counts = (full + 16 * nonempty).astype(np.int32)  # summed over pots (at most 15)
        # the faced object's part of the interaction key: its class and cooking state (idle, cooking, ready)
        state = (tick >= 0).astype(np.intp) + (tick >= time)
        self._w_faced_k = _BYTE_CLASS[byte] * 3 + state
        self._w_held_k = _BYTE_CLASS[byte] * (_NCLASS * 3)

    def _alloc(self) -> None:
        B, N = self.num_envs, self.n_cells
        self.pos = np.zeros((B, 2), dtype=np.intp)
        self.ori = np.zeros((B, 2), dtype=np.intp)
        self.hand = np.zeros((B, 2), dtype=np.int32)
        self.cell = np.zeros((B, N), dtype=np.int32)
        self.timestep = np.zeros(B, dtype=np.int64)
        self.ep_sparse = np.zeros(B, dtype=np.float64)
        self.ep_sparse_agent = np.zeros((B, 2), dtype=np.float64)
        self.ep_shaped = np.zeros((B, 2), dtype=np.float64)
        # episode counts of both event families: [..., :25] the reference's, [..., 25:] HSP's
        count_dtype = np.uint16 if self.horizon < 2**16 else np.int64  # a count never exceeds the horizon
        self.ep_counts = np.zeros((B, 2, _N_FLAGS), dtype=count_dtype)  # STAY / MOVEMENT kept apart:
        self.ep_stay = np.zeros((B, 2), dtype=np.int32)
        self.ep_move = np.zeros((B, 2), dtype=np.int32)
        # flat views for cheap indexing (the arrays above are only ever modified in place)
        self._pos_f, self._ori_f = self.pos.reshape(-1), self.ori.reshape(-1)
        self._hand_f, self._cell_f = self.hand.reshape(-1), self.cell.reshape(-1)
        # the encoding's code of every cell without the chefs (terrain and what lies there), kept up to
        # date where interactions change cells; pots are refreshed at each encode (they cook)
        self._code = np.zeros((B, N), dtype=np.int32)
        self._code_f = self._code.reshape(-1)
        self._counter_dishes = np.zeros(B, dtype=np.intp)  # for the reference's "useful dish pickup"

    # ------------------------------------------------------------------ reset
    def _clear(self, idx: np.ndarray) -> None:
        """Empty the kitchen and the hands of envs ``idx`` and restart their episode statistics."""
        self.cell[idx] = NONE
        self.hand[idx] = NONE
        self._code[idx] = self._terrain_offset  # an empty kitchen
        self._counter_dishes[idx] = 0
        self.ori[idx] = NORTH
        self.timestep[idx] = 0
        self.ep_sparse[idx] = 0
        self.ep_sparse_agent[idx] = 0
        self.ep_shaped[idx] = 0
        self.ep_counts[idx] = 0
        self.ep_stay[idx] = 0
        self.ep_move[idx] = 0

    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        self._clear(idx)
        if self.random_start:
            r0, r1 = self.region_cells
            p0 = r0[self.rng.integers(len(r0), size=idx.size)]
            p1 = r1[self.rng.integers(len(r1), size=idx.size)]
            clash = p1 == p0
            while clash.any():
                p1[clash] = r1[self.rng.integers(len(r1), size=int(clash.sum()))]
                clash = p1 == p0
            self.pos[idx, 0], self.pos[idx, 1] = p0, p1
        else:
            self.pos[idx] = self.start_cells

    def reset(self, seed: int | None = None) -> np.ndarray | None:
        """Reset every env to its start state; returns the observations (or None if ``obs=None``)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._loose_soups_cook = False
        self._reset_envs(self._arange)
        return self._observe()

    def _observe(self) -> np.ndarray | None:
        return None if self.obs_kind is None else self.encode(self.obs_kind)

    # ------------------------------------------------------------------ step
    def _pot_summary(self) -> np.ndarray:
        """Per env, before any interaction, the reference's ``pot_states`` in one integer: the
        number of full pots (cooking, ready, or 3 idle ingredients) plus 16 times the number of
        non-empty ones (cooking, ready, or 1-2 idle ingredients)."""
        counts = self._w_pot_counts.take(self._cell_f.take(self._pot_flat))
        total = counts[:, 0].copy()
        for j in range(1, counts.shape[1]):  # a few pots: column sums beat a reduction over a short axis
            total += counts[:, j]
        return total

    def step(self, actions: np.ndarray):
        """Advance every env by one joint action ``actions [num_envs, 2]`` (ints 0..5).

        Returns ``(obs, reward, done, info)``: the sparse reward per env, ``done`` per env, and
        ``info`` with ``sparse_reward_by_agent [B, 2]``, ``shaped_reward_by_agent [B, 2]`` (the
        configured weights), ``events [B, 2, 25]`` (the reference's ``event_infos``, names in
        :data:`EVENT_NAMES`), ``hsp_events [B, 2, 19]`` (:data:`HSP_EVENT_NAMES`), and, when an
        env finished its episode, ``episode``: a dict of arrays over those envs (``env_ids``,
        ``sparse_return``, ``sparse_return_by_agent``, ``shaped_return_by_agent``,
        ``event_counts``, ``hsp_event_counts``, ``length``).  With ``auto_reset`` the envs that
        finished are reset in the same call and their returned observation is the new episode's.
        """
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, 2):
            raise ConcordError(f"actions must have shape ({self.num_envs}, 2), got {acts.shape}")
        if acts.dtype != np.intp:
            if not np.issubdtype(acts.dtype, np.integer):
                raise ConcordError(f"actions must be integers in 0..5, got dtype {acts.dtype}")
            acts = acts.astype(np.intp)
        if (acts.view(np.uintp) > 5).any():  # negatives wrap to huge values
            raise ConcordError("actions must be integers in 0..5 (north, south, east, west, stay, interact)")
        B = self.num_envs
        flags = np.zeros((B, 2, _N_FLAGS), dtype=bool)  # this step's events, both families
        sparse = np.zeros((B, 2), dtype=np.float64)
        shaped = np.zeros((B, 2), dtype=np.float64)
        move, stay = acts < 4, acts == STAY
        flags[:, :, _F_STAY] = stay
        flags[:, :, _F_MOVE] = move
        self.ep_stay += stay
        self.ep_move += move
        interact = acts == INTERACT
        if interact.any():
            summary = self._pot_summary()  # from the state before either chef acts
            for p in (0, 1):
                ii = np.flatnonzero(interact[:, p])
                if ii.size:
                    self._interact(p, ii, summary, flags, sparse, shaped)

        # movement: both chefs move at once; a clash (same cell, or a swap) keeps both in place
        old = self.pos
        target = self._move_flat[old * 6 + acts]
        clash = (target[:, 0] == target[:, 1]) | ((target[:, 0] == old[:, 1]) & (target[:, 1] == old[:, 0]))
        np.copyto(self.pos, np.where(clash[:, None], old, target))
        np.copyto(self.ori, acts, where=move)

        # environment effects: a full idle soup starts cooking (old dynamics), cooking soups tick.
        # In play only pots hold unfinished soups; a loaded state may put one elsewhere, then all cells count.
        if self._loose_soups_cook:
            self.cell[:] = self._next_word[self.cell]
        else:
            pf = self._pot_flat
            self._cell_f[pf] = self._next_word.take(self._cell_f.take(pf))
        self.timestep += 1

        reward = sparse[:, 0] + sparse[:, 1]
        self.ep_sparse += reward
        self.ep_sparse_agent += sparse
        self.ep_shaped += shaped
        done = self.timestep >= self.horizon
        info: dict[str, Any] = {"sparse_reward_by_agent": sparse, "shaped_reward_by_agent": shaped,
                                "events": flags[:, :, :_N_EV], "hsp_events": flags[:, :, _N_EV:]}
        if done.any():
            ids = np.flatnonzero(done)
            info["episode"] = {
                "env_ids": ids,
                "sparse_return": self.ep_sparse[ids].copy(),
                "sparse_return_by_agent": self.ep_sparse_agent[ids].copy(),
                "shaped_return_by_agent": self.ep_shaped[ids].copy(),
                "event_counts": self.ep_counts[ids, :, :_N_EV].astype(np.int64),
                "hsp_event_counts": self._hsp_counts(ids),
                "length": self.timestep[ids].copy(),
            }
            if self.auto_reset:
                self._reset_envs(ids)
        return self._observe(), reward, done, info

    def _interaction_rule(self, terr: int, held: int, faced: int, state: int) -> dict:
        """What one chef's INTERACT does, as the reference's if/elif chain in ``resolve_interacts``.

        ``held`` and ``faced`` are object bytes, ``state`` the faced soup's cooking state (0 idle
        or nothing, 1 cooking, 2 ready).  The result says how the hand and the faced cell change
        (keep, take the other's word, or a constant word), which events always happen, which of
        the reference's usefulness checks applies and what it adds, and the rewards.
        """
        out = {"hand": ("keep", 0), "cell": ("keep", 0), "ev": [], "hsp": [], "use": _USE_NONE,
               "use_ev": [], "use_hsp": [], "shaped": 0.0, "shaped_useful": 0.0, "sparse": 0.0,
               "counter_dishes": 0}  # change in the number of dishes lying on counters
        hk, fk = held & 7, faced & 7
        name = {ONION: "onion", TOMATO: "tomato", DISH: "dish", SOUP: "soup"}
        if terr == _COUNTER:
            if held != NONE and faced == NONE:  # drop
                out.update(hand=("set", NONE), cell=("take", 0), ev=[f"{name[hk]}_drop"], hsp=[f"put_{name[hk]}_on_X"],
                           counter_dishes=int(hk == DISH))
                if hk in (ONION, TOMATO):
                    out.update(use=_USE_INGR_DROP, use_ev=[f"useful_{name[hk]}_drop"])
                elif hk == DISH:
                    out.update(use=_USE_DISH_DROP, use_ev=["useful_dish_drop"])
            elif held == NONE and faced != NONE:  # pick up
                out.update(hand=("take", 0), cell=("set", NONE), ev=[f"{name[fk]}_pickup"],
                           hsp=[f"pickup_{name[fk]}_from_X"], counter_dishes=-int(fk == DISH))
                if fk in (ONION, TOMATO):
                    out.update(use=_USE_INGR_PICK, use_ev=[f"useful_{name[fk]}_pickup"])
                elif fk == DISH:
                    out.update(use=_USE_DISH_PICK, use_ev=["useful_dish_pickup"])
            else:
                out["hsp"] = ["IDLE_INTERACT_X"]
        elif terr == _ONION_D and held == NONE:
            out.update(hand=("set", ONION), ev=["onion_pickup"], hsp=["pickup_onion_from_O"],
                       use=_USE_INGR_PICK, use_ev=["useful_onion_pickup"])
        elif terr == _TOMATO_D and held == NONE:  # the reference logs no event for this one
            out.update(hand=("set", TOMATO), hsp=["pickup_tomato_from_T"])
        elif terr == _DISH_D and held == NONE:
            out.update(hand=("set", DISH), ev=["dish_pickup"], hsp=["pickup_dish_from_D"], use=_USE_DISH_PICK,
                       use_ev=["useful_dish_pickup"], use_hsp=["USEFUL_DISH_PICKUP"],
                       shaped_useful=self.shaping["dish_pickup"])
        elif terr == _POT and held == NONE:
            if self._new_dyn:  # the new dynamics: an empty hand starts an idle, non-empty soup
                if fk == SOUP and state == 0 and (faced >> 3) & 3 > 0:
                    out["cell"] = ("set", faced + _TICK)
            else:  # nothing happens; HSP counts an idle interaction
                out["hsp"] = ["IDLE_INTERACT_EMPTY"]
        elif terr == _POT:
            if hk == DISH and fk == SOUP and state == 2:  # take the soup
                out.update(hand=("take", 0), cell=("set", NONE), ev=["soup_pickup"], hsp=["SOUP_PICKUP"],
                           shaped=self.shaping["soup_pickup"])
            elif hk in (ONION, TOMATO) and (faced == NONE or (fk == SOUP and state == 0 and (faced >> 3) & 3 < 3)):
                after = int(self._add[faced, int(hk == TOMATO)])
                old, new = self._best[faced], self._best[after]
                ing = name[hk]
                ev = [f"potting_{ing}"]
                ev += [f"optimal_{ing}_potting"] if old == new else []
                ev += [f"viable_{ing}_potting"] if new > 0 else []
                ev += [f"catastrophic_{ing}_potting"] if old > 0 and new == 0 else []
                ev += [f"useless_{ing}_potting"] if old == 0 else []
                out.update(hand=("set", NONE), cell=("set", after), ev=ev, hsp=["PLACEMENT_IN_POT"],
                           shaped=self.shaping["placement_in_pot"])
        elif terr == _SERVE and held != NONE:
            if hk == SOUP:
                out.update(hand=("set", NONE), ev=["soup_delivery"], hsp=["delivery"], sparse=float(self._value[held]))
        else:
            out["hsp"] = ["IDLE_INTERACT_EMPTY"]
        return out

    def _tabulate_rules(self) -> dict[str, np.ndarray]:
        """:meth:`_interaction_rule` for every (terrain, held class, faced class, cooking state)."""
        K = len(TERRAIN_CODES) * _NCLASS * _NCLASS * 3
        hand_mode, cell_mode = np.zeros(K, dtype=np.int8), np.zeros(K, dtype=np.int8)
        hand_const, cell_const = np.zeros(K, dtype=np.int32), np.zeros(K, dtype=np.int32)
        bits, use_bits = np.zeros(K, dtype=np.uint64), np.zeros(K, dtype=np.uint64)
        use, counter_dish = np.zeros(K, dtype=np.int8), np.zeros(K, dtype=np.int8)
        shaped, shaped_useful, sparse = np.zeros(K), np.zeros(K), np.zeros(K)
        n_ev = len(EVENT_NAMES)
        mode = {"keep": 0, "take": 1, "set": 2}

        def mask(evs, hsps):
            return sum(1 << EV[e] for e in evs) + sum(1 << (n_ev + HSP[h]) for h in hsps)

        for t in TERRAIN_CODES.values():
            for hc, held in enumerate(VALID_BYTES):
                for fc, faced in enumerate(VALID_BYTES):
                    for st in range(3):
                        k = ((t * _NCLASS + hc) * _NCLASS + fc) * 3 + st
                        r = self._interaction_rule(t, held, faced, st)
                        hand_mode[k], hand_const[k] = mode[r["hand"][0]], r["hand"][1]
                        cell_mode[k], cell_const[k] = mode[r["cell"][0]], r["cell"][1]
                        bits[k] = mask(r["ev"], r["hsp"])
                        use[k], use_bits[k] = r["use"], mask(r["use_ev"], r["use_hsp"])
                        shaped[k], shaped_useful[k], sparse[k] = r["shaped"], r["shaped_useful"], r["sparse"]
                        counter_dish[k] = r["counter_dishes"]
        table = dict(ints=np.stack([hand_mode, cell_mode, use, hand_const, cell_const, counter_dish],
                                   axis=1).astype(np.int32),
                     floats=np.stack([shaped, shaped_useful, sparse], axis=1), bits=bits, use_bits=use_bits)
        for arr in table.values():
            arr.flags.writeable = False  # shared between engines
        return table

    def _build_interaction_table(self) -> None:
        """Tabulate :meth:`_interaction_rule` over (terrain, held class, faced class, cooking state).

        The table depends only on the layout and the shaping weights, so it is built once per
        such pair in a process (about 0.1 s) and shared by every engine that uses them.
        """
        key = (self.layout, tuple(sorted(self.shaping.items())))
        if key not in _INTERACTION_TABLES:
            _INTERACTION_TABLES[key] = self._tabulate_rules()
        self._it = _INTERACTION_TABLES[key]
        self._it_terrain = self.terrain.astype(np.intp) * (_NCLASS * _NCLASS * 3)  # per faced cell

    def _hsp_counts(self, ids: np.ndarray) -> np.ndarray:
        """Episode counts of the HSP events of envs ``ids``."""
        counts = self.ep_counts[ids, :, _N_EV:].astype(np.int64)
        counts[:, :, _F_STAY - _N_EV] = self.ep_stay[ids]
        counts[:, :, _F_MOVE - _N_EV] = self.ep_move[ids]
        return counts

    def _interact(self, p: int, ii: np.ndarray, summary, flags, sparse, shaped) -> None:
        """Resolve chef ``p``'s INTERACT in envs ``ii`` by looking its outcome up in the table.

        Cells and hands are addressed through flat indices (``env * N + cell``, ``env * 2 + chef``)
        into flat views of the state, several times cheaper than 2-D fancy indexing.
        """
        N, it = self.n_cells, self._it
        cell_f, hand_f = self._cell_f, self._hand_f
        me = ii * 2 + p
        f = self.neighbor[self._pos_f[me], self._ori_f[me]]
        fc = ii * N + f  # the faced cell
        held, faced = hand_f[me], cell_f[fc]
        k = self._it_terrain[f] + self._w_held_k[held] + self._w_faced_k[faced]
        row = it["ints"][k]  # hand mode, cell mode, usefulness check, hand word, cell word
        gain_sparse = it["floats"][k]  # shaped, shaped if useful, sparse
        bits = it["bits"][k]
        gain = gain_sparse[:, 0].copy()
        use = row[:, 2]
        if use.any():
            r = np.flatnonzero(use)
            u = use[r]
            counts = summary[ii[r]]
            n_full, n_nonempty = counts & 15, counts >> 4
            all_full, no_full = n_full == len(self.pot_cells), n_full == 0
            other = hand_f[ii[r] * 2 + (1 - p)]
            ingr_drop = all_full & (other != DISH)
            useful = np.where(u == _USE_INGR_DROP, ingr_drop, np.where(u == _USE_INGR_PICK, ~ingr_drop,
                                                                       no_full & (other != ONION)))
            dish = u == _USE_DISH_PICK
            if dish.any():  # on the current state: after chef 1's interaction when this is chef 2
                e = ii[r[dish]]
                in_hands = (hand_f[e * 2] == DISH).astype(np.intp) + (hand_f[e * 2 + 1] == DISH)
                useful[dish] = (self._counter_dishes[e] == 0) & (in_hands < n_nonempty[dish])
            r = r[useful]
            bits[r] |= it["use_bits"][k[r]]
            gain[r] += gain_sparse[r, 1]
        # the hand and the faced cell: keep (0), take the other's word (1), or a constant word (2)
        hm, cm = row[:, 0], row[:, 1]
        hand_f[me] = np.where(hm == 0, held, np.where(hm == 1, faced, row[:, 3]))
        new_cell = np.where(cm == 0, faced, np.where(cm == 1, held, row[:, 4]))
        cell_f[fc] = new_cell
        self._counter_dishes[ii] += row[:, 5]  # a dish put on or taken from a counter
        self._code_f[fc] = self._terrain_offset[f] + self._w_loose9[new_cell]  # pots are refreshed by encode
        sparse.reshape(-1)[me] += gain_sparse[:, 2]
        shaped.reshape(-1)[me] += gain
        # event bits (little-endian uint64) -> one bool per event; STAY / MOVEMENT never come from here
        got = np.unpackbits(bits.view(np.uint8).reshape(-1, 8), axis=1, count=_N_FLAGS, bitorder="little").view(bool)
        flags.reshape(-1, _N_FLAGS)[me] = got  # an interacting chef neither stays nor moves: its row was empty
        # episode counts: beyond STAY / MOVEMENT only interacting chefs have events
        self.ep_counts.reshape(-1, _N_FLAGS)[me] += got

    def event_infos(self, events: np.ndarray) -> dict[str, np.ndarray]:
        """The step's events as the reference's ``event_infos`` dict: name -> bool array [B, 2]."""
        return {name: events[:, :, i] for i, name in enumerate(EVENT_NAMES)}

    # ------------------------------------------------------------------ encodings
    def encode(self, kind: str = "lossless") -> np.ndarray:
        """Observations of every env for both chefs' points of view: ``[B, 2, W, H, C]``.

        ``lossless`` equals the reference's ``lossless_state_encoding`` (26 channels, the
        observing chef's layers first); ``lossless20`` is HSP's old-format 20-channel encoding
        for onion-only layouts, whose cook-time channel holds the soup's cooking ticks, exactly as
        HSP's old environment computes it: an object of a type that a chef holds is shown only in
        the chefs' hands; the same type lying in the kitchen (on counters, soups in pots) is left
        out (:meth:`_hsp_hide`, docs/engine.md).

        Every cell gets an integer code (terrain, what lies or is held there, which chef stands
        there facing where, from this point of view); one ``np.take`` from a table of
        precomputed channel rows then writes the whole observation.
        """
        if kind not in ENCODINGS:
            raise ConcordError(f"unknown encoding {kind!r}; allowed: {', '.join(ENCODINGS)}")
        if kind == "lossless20" and self.layout.has_tomatoes:
            raise ConcordError(f"layout {self.layout.name!r} has tomatoes; the 20-channel old-format "
                               "encoding covers onion-only layouts, use 'lossless'")
        rows = self._encoding_rows(kind)
        codes = self.codes()
        if kind == "lossless20":
            codes = self._hsp_hide(codes)
        out = np.take(rows, codes, axis=0, mode="clip")  # codes are in range by construction
        if kind == "lossless":
            if self.timestep.max() > self.horizon - 40:
                out[self.timestep > self.horizon - 40, :, :, 25] = 1
        return out.reshape(self.num_envs, 2, self.width, self.height, rows.shape[1])

    def codes(self) -> np.ndarray:
        """Every cell's integer code from both chefs' points of view, ``[B, 2, N]`` (int32).

        The observation is a pure function of these codes and the timestep (see
        :meth:`decode`), so buffers can store the codes (a few bytes per cell) instead of the
        observation (one byte per cell and channel).
        """
        B, N = self.num_envs, self.n_cells
        s = self._code  # terrain and what lies on each cell, up to date but for the pots
        pf = self._pot_flat
        self._code_f[pf] = self._w_pot9.take(self._cell_f.take(pf)) + self._pot_offset
        pos, ori = self.pos, self.ori
        code = np.empty((B, 2, N), dtype=np.int32)
        code[:] = s[:, None]
        # the chefs' cells (floor, terrain offset 0): what they hold, and 1 + heading for the observer,
        # 5 + heading for the other chef (chef 0 observes in view 0, chef 1 in view 1)
        held = np.take(self._w_loose9, self.hand) + ori
        at = self._view0 + pos  # the chefs' cells in view 0; view 1 is N further on
        flat = code.reshape(-1)
        flat[at] = held + (1, 5)
        flat[at + N] = held + (5, 1)
        return code

    @property
    def num_codes(self) -> int:
        """How many distinct cell codes there are (every code is below this)."""
        return int(self._encoding_rows("lossless").shape[0])

    def decode(self, codes: np.ndarray, timestep: np.ndarray | int, kind: str = "lossless") -> np.ndarray:
        """Observations ``[..., W, H, C]`` from codes ``[..., N]`` (any leading axes) and the
        timestep of each (its axes are the leading ones of ``codes``; it broadcasts over the rest); equals :meth:`encode` for the same state."""
        if kind not in ENCODINGS:
            raise ConcordError(f"unknown encoding {kind!r}; allowed: {', '.join(ENCODINGS)}")
        rows = self._encoding_rows(kind)
        codes = np.asarray(codes)
        if kind == "lossless20":
            codes = self._hsp_hide(codes)
        out = np.take(rows, codes, axis=0, mode="clip")
        if kind == "lossless":
            late = np.asarray(timestep) > self.horizon - 40
            late = np.broadcast_to(late.reshape(late.shape + (1,) * (codes.ndim - 1 - late.ndim)), codes.shape[:-1])
            if late.any():
                out[late, :, 25] = 1
        return out.reshape(*codes.shape[:-1], self.width, self.height, rows.shape[1])

    def _hsp_hide(self, codes: np.ndarray) -> np.ndarray:
        """The codes ``[..., N]`` of one point of view with HSP's old-format hiding rule applied:
        every object lying in the kitchen (on a counter, or a soup in a pot) whose type (onion,
        tomato, dish, soup) a chef holds is taken out of its cell, the terrain and the chefs kept.

        HSP's old environment lists a state's objects by type as ``unowned_objects_by_type.copy()``
        updated with ``player_objects_by_type``; the update replaces a type's whole list, so a type
        that a chef holds shows only the held objects, and its 20-channel encoding reads that
        listing.  The held objects are in the chefs' cells of the codes (a chef stands on floor,
        where nothing else can lie), so the rule is a function of the codes alone.
        """
        if self._hide_tables is None:
            T = self._max_time
            S = 36 + 16 * (T + 1)
            code = np.arange(7 * S * 9)
            chef, content = code % 9, (code // 9) % S
            kind = np.minimum(content, SOUP)  # 0 nothing, 1 onion, 2 tomato, 3 dish, 4 and up a soup
            bit = np.where(kind > 0, 1 << kind, 0)
            held = np.where(chef > 0, bit, 0).astype(np.uint8)  # what a chef holds (its cell)
            lying = np.where(chef == 0, bit, 0).astype(np.uint8)  # what lies on a cell without a chef
            self._hide_tables = (held, lying, (code - 9 * content).astype(np.int32))
        held, lying, bare = self._hide_tables
        held_types = np.bitwise_or.reduce(np.take(held, codes, mode="clip"), axis=-1)[..., None]
        hide = (np.take(lying, codes, mode="clip") & held_types) != 0
        if not hide.any():
            return codes
        return np.where(hide, np.take(bare, codes, mode="clip"), codes)

    def _encoding_rows(self, kind: str) -> np.ndarray:
        """Channel rows of every cell code ``(terrain * S + content) * 9 + chef``, built once per kind.

        Content codes: 0 nothing, 1 onion, 2 tomato, 3 dish, 4 + r a soup outside a pot, 20 + r an
        idle soup in a pot, 36 + r * (T + 1) + t a cooking or ready soup in a pot with t ticks to
        go (r = recipe key, T = longest cook time).  Chef codes: 0 none, 1-4 the observer facing
        north/south/east/west, 5-8 the other chef.
        """
        if kind in self._rows:
            return self._rows[kind]
        T = self._max_time
        S = 36 + 16 * (T + 1)
        C = 26 if kind == "lossless" else 20
        static = (_POT, _COUNTER, _ONION_D, _TOMATO_D, _DISH_D, _SERVE) if kind == "lossless" else (
            _POT, _COUNTER, _ONION_D, _DISH_D, _SERVE)
        rows = np.zeros((7, S, 9, C), dtype=self.obs_dtype)
        for i, t in enumerate(static):
            rows[t, :, :, 10 + i] = 1
        for chef in range(1, 9):
            slot, heading = divmod(chef - 1, 4)
            rows[:, :, chef, slot] = 1
            rows[:, :, chef, 2 + 4 * slot + heading] = 1
        if kind == "lossless":
            rows[:, 1, :, 23] = 1
            rows[:, 2, :, 24] = 1
            rows[:, 3, :, 22] = 1
        else:
            rows[:, 1, :, 19] = 1
            rows[:, 3, :, 18] = 1
        for no in range(4):
            for nt in range(4 - no):
                r = no * 4 + nt
                if kind == "lossless":
                    rows[:, 4 + r, :, 18], rows[:, 4 + r, :, 19], rows[:, 4 + r, :, 21] = no, nt, 1
                    rows[:, 20 + r, :, 16], rows[:, 20 + r, :, 17] = no, nt
                else:
                    rows[:, 4 + r, :, 17] = 1
                    rows[:, 20 + r, :, 15] = no + nt
                for left in range(T + 1):
                    k = 36 + r * (T + 1) + left
                    if kind == "lossless":
                        rows[:, k, :, 18], rows[:, k, :, 19], rows[:, k, :, 20] = no, nt, left
                        rows[:, k, :, 21] = left == 0
                    else:
                        rows[:, k, :, 15] = no + nt
                        rows[:, k, :, 16] = max(int(self.recipe_time[r]) - left, 0)
        self._rows[kind] = rows.reshape(-1, C)
        return self._rows[kind]

    # ------------------------------------------------------------------ state dicts
    def _pos_xy(self, cell: int) -> tuple[int, int]:
        return (int(cell) // self.height, int(cell) % self.height)

    def _object_dict(self, byte: int, xy: tuple[int, int], tick: int) -> dict:
        kind, ingredients = unpack(byte)
        if kind != SOUP:
            return {"name": OBJECT_NAMES[kind], "position": xy}
        idle = tick < 0
        time = int(self._time[byte])
        ready = (not idle) and tick >= time
        return {
            "name": "soup", "position": xy,
            "_ingredients": [{"name": i, "position": xy} for i in ingredients],
            "cooking_tick": int(tick), "is_cooking": (not idle) and not ready, "is_ready": bool(ready),
            "is_idle": bool(idle), "cook_time": -1 if idle else time, "_cooking_tick": int(tick),
        }

    @staticmethod
    def _orders_dicts(orders) -> list[dict]:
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
                word = int(self.hand[b, p])
                held = None if word == NONE else self._object_dict(word & 255, xy, (word >> 8) - 1)
                players.append({"position": xy, "orientation": DIRECTIONS[int(self.ori[b, p])],
                                "held_object": held})
            objects = [self._object_dict(int(self.cell[b, c]) & 255, self._pos_xy(c), (int(self.cell[b, c]) >> 8) - 1)
                       for c in np.flatnonzero(self.cell[b])]
            objects.sort(key=lambda o: o["position"])
            out.append({"players": players, "objects": objects, "bonus_orders": [dict(o) for o in bonus],
                        "all_orders": [dict(o) for o in all_orders], "timestep": int(self.timestep[b])})
        return out

    def _parse_object(self, o: Any, where: str) -> tuple[int, tuple[int, int], int]:
        """(packed byte, position, tick) of an object dict in the reference's or the legacy format."""
        if not isinstance(o, dict) or o.get("name") not in _OBJ_CODE:
            raise ConcordError(f"{where}: expected an object dict with name onion, tomato, dish or soup, got {o!r}")
        kind = _OBJ_CODE[o["name"]]
        try:
            xy = (int(o["position"][0]), int(o["position"][1]))
        except (KeyError, TypeError, IndexError, ValueError):
            raise ConcordError(f"{where}: object without a valid 'position'") from None
        if kind != SOUP:
            return kind, xy, -1
        if "_ingredients" in o:
            names = [i["name"] if isinstance(i, dict) else i for i in o["_ingredients"]]
            tick = int(o.get("cooking_tick", o.get("_cooking_tick", -1)))
        elif "state" in o:  # legacy [type, n, cook_time], as the reference's from_dict reads it
            soup_type, count, t = o["state"]
            names = [soup_type] * int(count)
            tick = -1 if int(t) == 0 else int(t)
        else:
            raise ConcordError(f"{where}: a soup needs '_ingredients' (or the legacy 'state')")
        if len(names) > 3 or any(i not in ("onion", "tomato") for i in names):
            raise ConcordError(f"{where}: a soup holds at most 3 ingredients, each onion or tomato; got {names}")
        byte = pack(SOUP, names)
        if "state" in o and int(o["state"][2]) >= 20:
            tick = int(self._time[byte])  # the reference's legacy branch: finished soups are ready
        if tick < -1 or tick > self._time[byte]:
            raise ConcordError(f"{where}: cooking tick {tick} is outside -1 (idle) .. {int(self._time[byte])} "
                               "(its cook time); the Python game never cooks past the cook time "
                               "(the 2019 data needs its cook counter capped at 20)")
        return byte, xy, tick

    def _cell_of(self, xy: tuple[int, int], where: str) -> int:
        x, y = xy
        if not (0 <= x < self.width and 0 <= y < self.height):
            raise ConcordError(f"{where}: position {xy} is outside the {self.width}x{self.height} grid")
        return x * self.height + y

    def set_state_dicts(self, dicts: list[dict]) -> np.ndarray | None:
        """Load one state dict per env (the reference's ``to_dict`` format, or the 2019 data's
        legacy format).  All dicts are checked before any env changes: a bad one raises a
        ConcordError naming it and leaves every env as it was.  Episode statistics restart.
        Returns the observations."""
        if len(dicts) != self.num_envs:
            raise ConcordError(f"set_state_dicts needs {self.num_envs} states, got {len(dicts)}")
        B, N = self.num_envs, self.n_cells
        pos, ori = np.zeros((B, 2), dtype=np.intp), np.zeros((B, 2), dtype=np.intp)
        hand, hand_tick = np.zeros((B, 2), dtype=np.int32), np.full((B, 2), -1, dtype=np.int32)
        cell, cell_tick = np.zeros((B, N), dtype=np.int32), np.full((B, N), -1, dtype=np.int32)
        timestep = np.zeros(B, dtype=np.int64)
        for b, d in enumerate(dicts):
            where = f"state {b}"
            players = d.get("players") if isinstance(d, dict) else None
            if not isinstance(players, (list, tuple)) or len(players) != 2:
                raise ConcordError(f"{where}: 'players' must list two chefs")
            for p, pl in enumerate(players):
                try:
                    xy, heading = tuple(pl["position"]), tuple(pl["orientation"])
                except (KeyError, TypeError):
                    raise ConcordError(f"{where}, player {p}: needs 'position' and 'orientation'") from None
                c = self._cell_of(xy, f"{where}, player {p}")
                if not self.walkable[c]:
                    raise ConcordError(f"{where}, player {p}: position {xy} is not a floor tile")
                if heading not in DIRECTIONS:
                    raise ConcordError(f"{where}, player {p}: orientation {heading} is not one of {DIRECTIONS}")
                pos[b, p], ori[b, p] = c, DIRECTIONS.index(heading)
                ho = pl.get("held_object")
                if ho is not None:
                    hand[b, p], _, hand_tick[b, p] = self._parse_object(ho, f"{where}, player {p} held_object")
            if pos[b, 0] == pos[b, 1]:
                raise ConcordError(f"{where}: both chefs stand on the same tile")
            objects = d.get("objects", [])
            if isinstance(objects, dict):  # legacy {"x,y": obj}
                objects = list(objects.values())
            for i, o in enumerate(objects):
                byte, xy, tick = self._parse_object(o, f"{where}, objects[{i}]")
                c = self._cell_of(xy, f"{where}, objects[{i}]")
                kind = byte & 7
                if not (self.is_counter[c] or (self.is_pot[c] and kind == SOUP)):
                    raise ConcordError(f"{where}, objects[{i}]: a {OBJECT_NAMES[kind]} at {xy} is on neither a "
                                       "counter nor (for soups) a pot")
                if cell[b, c] != NONE:
                    raise ConcordError(f"{where}, objects[{i}]: two objects at {xy}")
                cell[b, c], cell_tick[b, c] = byte, tick
            timestep[b] = int(d.get("timestep", 0))
        self._clear(self._arange)
        for dst, src in ((self.pos, pos), (self.ori, ori), (self.hand, hand + (hand_tick + 1) * _TICK),
                         (self.cell, cell + (cell_tick + 1) * _TICK), (self.timestep, timestep)):
            dst[...] = src
        loose = (cell >= SOUP) & ~self.is_pot
        unfinished = ((cell_tick >= 0) & (cell_tick < self._time[cell])) | ((cell_tick < 0) & (_NING[cell] == 3))
        self._loose_soups_cook = bool((loose & unfinished).any())
        self._code[:] = np.take(self._w_loose9, self.cell) + self._terrain_offset
        self._counter_dishes[:] = (self.cell[:, self.counter_cells] == DISH).sum(1)
        return self._observe()

    # ------------------------------------------------------------------ snapshots
    _SNAPSHOT_ARRAYS = ("pos", "ori", "hand", "cell", "timestep", "ep_sparse", "ep_sparse_agent", "ep_shaped",
                        "ep_counts", "ep_stay", "ep_move", "_code", "_counter_dishes")

    def snapshot(self) -> tuple[dict[str, np.ndarray], dict]:
        """The batch's whole mutable state, for a training run that must resume exactly: copies of the
        raw arrays (episode statistics included, unlike :meth:`get_state_dicts`) and a JSON-able dict
        (the random-start generator's state).  Only :meth:`restore` of an env built with the same
        arguments reads it back."""
        arrays = {k: getattr(self, k).copy() for k in self._SNAPSHOT_ARRAYS}
        return arrays, {"loose_soups_cook": bool(self._loose_soups_cook), "rng": self.rng.bit_generator.state}

    def restore(self, arrays: dict[str, np.ndarray], extra: dict) -> np.ndarray | None:
        """Put back what :meth:`snapshot` took; returns the observations."""
        for k in self._SNAPSHOT_ARRAYS:
            dst, src = getattr(self, k), np.asarray(arrays[k])
            if src.shape != dst.shape or src.dtype != dst.dtype:
                raise ConcordError(f"snapshot array {k!r} is {src.dtype}{list(src.shape)}, this env needs "
                                   f"{dst.dtype}{list(dst.shape)}")
            dst[...] = src  # in place: the flat views stay valid
        self._loose_soups_cook = bool(extra["loose_soups_cook"])
        self.rng.bit_generator.state = extra["rng"]
        return self._observe()

    # ------------------------------------------------------------------ helpers
    def render_text(self, b: int = 0) -> str:
        """A plain-text picture of env ``b``: objects as o/t/d/s, chefs as arrows of their heading."""
        arrows = "^v><"
        rows = [list(r) for r in self.layout.terrain]
        marks = {ONION: "o", TOMATO: "t", DISH: "d", SOUP: "s"}
        for c in np.flatnonzero(self.cell[b]):
            x, y = self._pos_xy(c)
            rows[y][x] = marks[int(self.cell[b, c]) & 7]
        for p in (0, 1):
            x, y = self._pos_xy(self.pos[b, p])
            rows[y][x] = arrows[int(self.ori[b, p])]
        return "\n".join("".join(r) for r in rows)
