"""The batched SMAC-like combat simulator.

Every battle of a batch advances in one vectorised ``step``: the state is a bundle of numpy arrays
with a leading batch axis (``B`` battles, ``U = n_allies + n_enemies`` units, allies first), and
the transition is written with masks, gathers and ``where``, never a Python loop over battles.
The only loop is over the 8 game ticks of a step (SMAC's ``step_mul``).

Units and constants: :mod:`concordctl.envs.combat.units`; maps, roles and limits:
:mod:`concordctl.envs.combat.maps`.  A plain-Python, one-battle transcription of the same rules
(:mod:`concordctl.envs.combat.reference`) is checked against this one by ``tests/test_combat.py``
and is what ``concordctl env bench`` compares with.

Rules of a step
---------------
- Orders come from the allies' SMAC actions (0 no-op, 1 stop, 2-5 move north/south/east/west,
  ``6 + j`` attack enemy j) and from the scripted enemy, and hold for the whole step.  An action
  that is not available (see :meth:`CombatVecEnv.avail_actions`) acts as stop (no-op for a dead
  unit).
- The scripted enemy, like SC2's attack-move, orders every enemy to attack the nearest live ally
  (it is the nearest visible one whenever any ally is within sight): it walks towards it and
  fires once it is within weapon range.  ``step(..., enemy_actions=...)`` replaces it with SMAC
  actions for the enemies (attack j = ally j).
- In each tick (1/22.4 s): weapon cooldowns and shield-regeneration delays run down; a unit with
  an attack order on a live target fires if the target is within reach (weapon range plus both
  radii) and its cooldown is 0 (the cooldown restarts), or else walks towards it at full speed,
  stopping just inside reach; a unit with a move order moves at its speed (a SMAC move order
  targets a point 2 away, which no unit here reaches within a step); stop and no-op stand still
  (SC2's idle units would pick targets by themselves; here they do not).  Every decision uses the
  state at the start of the tick, so shots are simultaneous and two last units can kill each other
  (a draw: the battle ends, not won).
- Damage: the blows landing on one unit in a tick are pooled.  Shields absorb the pooled damage
  first; what gets through loses the unit's armour once per blow landed that tick (so one blow
  that breaks a shield loses it once, as in SC2) and comes off health.  A unit at 0 health dies.
  Shields regenerate 2 per second after 10 s without damage.
- Overlapping live units are pushed apart (SMAX's rule: each of a pair moves half the overlap
  away; overlaps under 0.001 are ignored), and every unit stays on the 32 x 32 map.

Reward (SMAC's, ``reward_only_positive``): ``|damage to enemy health and shields + 10 per enemy
killed| + 200`` for a win, divided by ``max_reward / reward_scale_rate`` with ``max_reward = sum of
enemy max health and shield + 10 * n_enemies + 200`` (so the return of a win is 20 unless enemy
shields regenerated; the absolute value makes regeneration itself pay a little, as in SMAC).
An episode ends when every enemy is dead (won if an ally lives), every ally is dead, or the map's
episode limit is reached (``info["timeout"]``, not won).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from concordctl.errors import ConcordError
from concordctl.envs.combat.maps import CombatMap, get_map
from concordctl.envs.combat.units import (
    LOOPS_PER_SECOND,
    MOVE_AMOUNT,
    SHIELD_REGEN_DELAY,
    SHIELD_REGEN_RATE,
    SHOOT_RANGE,
    TICK_SECONDS,
    TICKS_PER_STEP,
    UNIT_TYPES,
    damage_matrix,
)

NOOP, STOP, NORTH, SOUTH, EAST, WEST = range(6)
N_ACTIONS_NO_ATTACK = 6
ACTION_NAMES = ("no-op", "stop", "north", "south", "east", "west")
# the unit vector of each move action (north is +y, as in SMAC)
MOVE_X = np.array([0, 0, 0, 0, 1, -1], dtype=np.float64)
MOVE_Y = np.array([0, 0, 1, -1, 0, 0], dtype=np.float64)
APPROACH_MARGIN = 1e-3  # a walking attacker stops this far inside its reach
OVERLAP_TOLERANCE = 1e-3  # two units overlapping by less than this are not pushed apart


def action_name(a: int) -> str:
    return ACTION_NAMES[a] if a < N_ACTIONS_NO_ATTACK else f"attack {a - N_ACTIONS_NO_ATTACK}"


class CombatVecEnv:
    """``num_envs`` battles of one map stepped together.

    Parameters
    ----------
    map_name: ``3m``, ``4m``, ``2s1z``, ``2z1s`` (or a :class:`CombatMap`).
    num_envs: battles in the batch.
    seed: seeds the generator of the start-position jitter.
    auto_reset: a battle that ends is reset inside the same ``step`` (its returned observation is
        the new episode's first; ``info["episode"]`` holds the finished one).  Without it, a
        finished battle stays as it ended: further steps change nothing and report done, reward 0.
    obs: compute the agents' observations in ``reset``/``step`` (``False``: they return None).
    obs_last_action, state_last_action: SMAC's options (defaults False / True, as SMAC's).
    episode_limit: override the map's limit.
    reward_scale, reward_scale_rate: SMAC's reward scaling (on, 20).
    enemy_sticky: the scripted enemy keeps a live target while it stays within sight instead of
        re-choosing the nearest ally every step (a harder enemy; off by default).

    Arrays (``[B, U]`` unless said, allies first; read them, or set them with :meth:`set_units`):
    ``pos [B, U, 2]``, ``health``, ``shield``, ``cooldown`` (seconds until the weapon is ready),
    ``shield_delay`` (seconds until shields regenerate), ``alive``, ``timestep [B]``.
    """

    def __init__(self, map_name: str | CombatMap, num_envs: int = 1, seed: int = 0, auto_reset: bool = True,
                 obs: bool = True, obs_last_action: bool = False, state_last_action: bool = True,
                 episode_limit: int | None = None, reward_scale: bool = True, reward_scale_rate: float = 20.0,
                 enemy_sticky: bool = False):
        m = get_map(map_name)
        if int(num_envs) < 1:
            raise ConcordError(f"num_envs must be a positive integer, got {num_envs}")
        self.map = m
        self.map_name = m.name
        self.num_envs = B = int(num_envs)
        self.n_allies, self.n_enemies = nA, nE = m.n_allies, m.n_enemies
        self.n_units = U = nA + nE
        self.n_actions = m.n_actions
        self.ai_units, self.teammate_units = list(m.ai_units), list(m.teammate_units)
        self.episode_limit = int(episode_limit if episode_limit is not None else m.episode_limit)
        if self.episode_limit < 1:
            raise ConcordError(f"episode_limit must be a positive integer, got {episode_limit}")
        self.auto_reset, self.obs_enabled = bool(auto_reset), bool(obs)
        self.enemy_sticky = bool(enemy_sticky)
        self.obs_last_action, self.state_last_action = bool(obs_last_action), bool(state_last_action)
        self.reward_scale, self.reward_scale_rate = bool(reward_scale), float(reward_scale_rate)
        self.max_reward = m.max_reward
        self._reward_div = self.max_reward / self.reward_scale_rate if self.reward_scale else 1.0
        self.width, self.height = float(m.width), float(m.height)
        self.rng = np.random.default_rng(seed)

        # ---- per-unit constants [U]
        self.unit_types = list(m.allies + m.enemies)
        ut = [UNIT_TYPES[t] for t in self.unit_types]

        def col(attr):
            return np.array([float(getattr(u, attr)) for u in ut])

        self.health_max, self.shield_max, self.armour = col("health"), col("shield"), col("armour")
        self.attacks, self.range, self.cooldown_max = col("attacks"), col("range"), col("cooldown")
        self.speed, self.sight, self.radius = col("speed"), col("sight"), col("radius")
        self.smac_max_cooldown = col("smac_max_cooldown")
        self.dmg = damage_matrix(self.unit_types)
        self.has_shields = bool((self.shield_max > 0).any())
        self._smax_safe = np.where(self.shield_max > 0, self.shield_max, 1.0)
        # type bits (SMAC: none on single-type maps)
        self.type_bits = m.unit_type_bits
        self.type_onehot = np.zeros((U, max(self.type_bits, 1)))
        if self.type_bits:
            for i, t in enumerate(self.unit_types):
                self.type_onehot[i, m.unit_types.index(t)] = 1.0
        # start formation: columns around the team centres
        base = np.zeros((U, 2))
        for lo, n, (cx, cy) in ((0, nA, m.ally_centre), (nA, nE, m.enemy_centre)):
            for k in range(n):
                base[lo + k] = (cx, cy + (k - (n - 1) / 2) * m.spacing)
        self.start_pos = base
        self.jitter = float(m.jitter)

        # ---- feature layout (SMAC's get_obs_agent / get_state)
        sb_a, sb_e, tb = m.shield_bits_ally, m.shield_bits_enemy, self.type_bits
        self.nf_en = 4 + 1 + sb_e + tb
        self.nf_al = 4 + 1 + sb_a + tb + (self.n_actions if self.obs_last_action else 0)
        self.nf_own = 1 + sb_a + tb
        self.obs_dim = 4 + nE * self.nf_en + (nA - 1) * self.nf_al + self.nf_own
        self.nf_al_state = 4 + sb_a + tb
        self.nf_en_state = 3 + sb_e + tb
        self.state_dim = nA * self.nf_al_state + nE * self.nf_en_state + (
            nA * self.n_actions if self.state_last_action else 0)
        # unit pairs i < j for the push-apart: x @ D is x_i - x_j
        pi, pj = np.triu_indices(U, 1)
        D = np.zeros((U, pi.size))
        D[pi, np.arange(pi.size)], D[pj, np.arange(pi.size)] = 1.0, -1.0
        self._pair_diff, self._pair_rsum, self._pairs = D, self.radius[pi] + self.radius[pj], (pi, pj)
        self._others = np.array([[j for j in range(nA) if j != i] for i in range(nA)], dtype=np.intp).reshape(nA, nA - 1)

        # ---- state
        self.pos = np.zeros((B, U, 2))
        self.health = np.zeros((B, U))
        self.shield = np.zeros((B, U))
        self.cooldown = np.zeros((B, U))
        self.shield_delay = np.zeros((B, U))
        self.alive = np.zeros((B, U), dtype=bool)
        self.timestep = np.zeros(B, dtype=np.int64)
        self.last_action = np.full((B, nA), -1, dtype=np.int64)  # -1: none yet (a zero one-hot)
        self.ended = np.zeros(B, dtype=bool)
        self.enemy_target = np.full((B, nE), -1, dtype=np.intp)
        self.ep_return = np.zeros(B)
        self._arange = np.arange(B)
        self._unit_idx = np.arange(U)
        self._flat_rows = (self._arange * U)[:, None]
        self._avail = np.zeros((B, nA, self.n_actions), dtype=bool)
        self._obs: np.ndarray | None = None
        self.reset()

    # ------------------------------------------------------------------ reset and hand-made states
    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        j = self.jitter
        self.pos[idx] = self.start_pos + self.rng.uniform(-j, j, size=(idx.size, self.n_units, 2))
        self.health[idx] = self.health_max
        self.shield[idx] = self.shield_max
        self.cooldown[idx] = 0.0
        self.shield_delay[idx] = 0.0
        self.alive[idx] = True
        self.timestep[idx] = 0
        self.last_action[idx] = -1
        self.ended[idx] = False
        self.enemy_target[idx] = -1
        self.ep_return[idx] = 0.0

    def reset(self, seed: int | None = None, env_ids=None) -> np.ndarray | None:
        """Start new episodes (all envs, or ``env_ids``); returns the observations of all envs."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        idx = self._arange if env_ids is None else np.asarray(env_ids, dtype=np.intp).reshape(-1)
        self._reset_envs(idx)
        return self._refresh()

    def set_units(self, env_ids=None, *, pos=None, health=None, shield=None, cooldown=None,
                  shield_delay=None, timestep=None) -> np.ndarray | None:
        """Put hand-made battles into envs ``env_ids`` (default all), for tests and analysis.

        Each given array broadcasts to ``[n, U, 2]`` (``pos``) or ``[n, U]`` (the others; seconds
        for ``cooldown`` and ``shield_delay``), ``n = len(env_ids)``, units allies first (see
        ``unit_types``); ``timestep`` to ``[n]``.  What is not given keeps its value.  A unit
        with health 0 is dead (its shield and cooldown become 0).  The envs start a new episode
        record (return 0, no last action).  Everything is checked before any env changes.
        Returns the observations of all envs.

        Example: ``env.set_units([0], pos=[[10, 16], [10, 17], [10, 18], [15, 16], [25, 17],
        [25, 18]], health=[45, 45, 45, 45, 0, 0])`` puts one live enemy 5 from ally 0.
        """
        idx = self._arange if env_ids is None else np.asarray(env_ids, dtype=np.intp).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_envs):
            raise ConcordError(f"set_units: env ids must be in 0..{self.num_envs - 1}")
        n, U = idx.size, self.n_units

        def arr(name, value, shape, lo, hi=None):
            try:
                a = np.broadcast_to(np.asarray(value, dtype=np.float64), shape).copy()
            except ValueError:
                raise ConcordError(f"set_units: {name} must broadcast to {shape}") from None
            if not np.isfinite(a).all() or (a < lo).any() or (hi is not None and (a > hi + 1e-9).any()):
                raise ConcordError(f"set_units: {name} must be finite and within {lo} .. "
                                   f"{'its maximum' if hi is not None else 'any'}")
            return a

        new = {}
        if pos is not None:
            p = arr("pos", pos, (n, U, 2), 0.0)
            if (p[..., 0] > self.width).any() or (p[..., 1] > self.height).any():
                raise ConcordError(f"set_units: positions must lie on the {self.width:g} x {self.height:g} map")
            new["pos"] = p
        if health is not None:
            new["health"] = arr("health", health, (n, U), 0.0, np.broadcast_to(self.health_max, (n, U)))
        if shield is not None:
            new["shield"] = arr("shield", shield, (n, U), 0.0, np.broadcast_to(self.shield_max, (n, U)))
        if cooldown is not None:
            new["cooldown"] = arr("cooldown", cooldown, (n, U), 0.0)
        if shield_delay is not None:
            new["shield_delay"] = arr("shield_delay", shield_delay, (n, U), 0.0)
        if timestep is not None:
            t = np.broadcast_to(np.asarray(timestep, dtype=np.int64), (n,))
            if (t < 0).any():
                raise ConcordError("set_units: timestep must be >= 0")
            new["timestep"] = t
        for k, v in new.items():
            getattr(self, k)[idx] = v
        alive = self.health[idx] > 0
        self.alive[idx] = alive
        self.shield[idx] = np.where(alive, self.shield[idx], 0.0)
        self.cooldown[idx] = np.where(alive, self.cooldown[idx], 0.0)
        self.last_action[idx] = -1
        self.ended[idx] = False
        self.ep_return[idx] = 0.0
        return self._refresh()

    # ------------------------------------------------------------------ observations
    def _refresh(self) -> np.ndarray | None:
        """Geometry, availability masks and (if enabled) observations of the current state."""
        nA = self.n_allies
        x, y = self.pos[..., 0], self.pos[..., 1]
        ax, ay, ex, ey = x[:, :nA], y[:, :nA], x[:, nA:], y[:, nA:]
        self._dx_ae = ex[:, None, :] - ax[:, :, None]  # [B, nA, nE]: enemy relative to ally
        self._dy_ae = ey[:, None, :] - ay[:, :, None]
        self._d_ae = np.sqrt(self._dx_ae * self._dx_ae + self._dy_ae * self._dy_ae)
        aa, ea = self.alive[:, :nA], self.alive[:, nA:]
        av = self._avail
        av[:, :, NOOP] = ~aa
        av[:, :, STOP] = aa
        half = MOVE_AMOUNT / 2
        av[:, :, NORTH] = aa & (ay + half < self.height)
        av[:, :, SOUTH] = aa & (ay - half >= 0)
        av[:, :, EAST] = aa & (ax + half < self.width)
        av[:, :, WEST] = aa & (ax - half >= 0)
        av[:, :, N_ACTIONS_NO_ATTACK:] = aa[:, :, None] & ea[:, None, :] & (self._d_ae <= SHOOT_RANGE)
        self._obs = self._observe() if self.obs_enabled else None
        return self._obs

    def avail_actions(self) -> np.ndarray:
        """SMAC's availability masks of the allies, ``bool [B, n_allies, n_actions]``: a dead unit
        has only no-op; a live one stop, the moves whose point 1 away is on the map, and attack j
        for every live enemy j within 6 (SMAC's shooting range) of it."""
        return self._avail.copy()

    def get_obs(self) -> np.ndarray:
        """The allies' observations ``float32 [B, n_allies, obs_dim]`` of the current state."""
        return self._observe()

    def _observe(self) -> np.ndarray:
        B, nA, nE = self.num_envs, self.n_allies, self.n_enemies
        m = self.map
        tb = self.type_bits
        out = np.zeros((B, nA, self.obs_dim), dtype=np.float32)
        aa, ea = self.alive[:, :nA], self.alive[:, nA:]
        sight = self.sight[:nA][None, :, None]
        # move features: the availability of the four moves
        out[:, :, 0:4] = self._avail[:, :, NORTH:WEST + 1]
        # enemy features
        o = 4
        E = out[:, :, o:o + nE * self.nf_en].reshape(B, nA, nE, self.nf_en)
        vis = aa[:, :, None] & ea[:, None, :] & (self._d_ae < sight)
        E[..., 0] = self._avail[:, :, N_ACTIONS_NO_ATTACK:]
        E[..., 1] = np.where(vis, self._d_ae / sight, 0.0)
        E[..., 2] = np.where(vis, self._dx_ae / sight, 0.0)
        E[..., 3] = np.where(vis, self._dy_ae / sight, 0.0)
        E[..., 4] = np.where(vis, (self.health[:, nA:] / self.health_max[nA:])[:, None, :], 0.0)
        k = 5
        if m.shield_bits_enemy:
            E[..., k] = np.where(vis, (self.shield[:, nA:] / self._smax_safe[nA:])[:, None, :], 0.0)
            k += 1
        if tb:
            E[..., k:k + tb] = vis[..., None] * self.type_onehot[nA:][None, None]
        o += nE * self.nf_en
        # ally features (the other allies, in order)
        if nA > 1:
            A = out[:, :, o:o + (nA - 1) * self.nf_al].reshape(B, nA, nA - 1, self.nf_al)
            rows, oth = np.arange(nA)[:, None], self._others
            x, y = self.pos[:, :nA, 0], self.pos[:, :nA, 1]
            dx = (x[:, None, :] - x[:, :, None])[:, rows, oth]  # [B, nA, nA - 1]
            dy = (y[:, None, :] - y[:, :, None])[:, rows, oth]
            d = np.sqrt(dx * dx + dy * dy)
            visa = aa[:, :, None] & aa[:, oth] & (d < sight)
            A[..., 0] = visa
            A[..., 1] = np.where(visa, d / sight, 0.0)
            A[..., 2] = np.where(visa, dx / sight, 0.0)
            A[..., 3] = np.where(visa, dy / sight, 0.0)
            A[..., 4] = np.where(visa, (self.health[:, :nA] / self.health_max[:nA])[:, oth], 0.0)
            k = 5
            if m.shield_bits_ally:
                A[..., k] = np.where(visa, (self.shield[:, :nA] / self._smax_safe[:nA])[:, oth], 0.0)
                k += 1
            if tb:
                A[..., k:k + tb] = visa[..., None] * self.type_onehot[:nA][oth][None]
                k += tb
            if self.obs_last_action:
                la = self.last_action[:, oth]  # [B, nA, nA - 1]
                A[..., k:] = visa[..., None] & (la[..., None] == np.arange(self.n_actions))
            o += (nA - 1) * self.nf_al
        # own features
        out[:, :, o] = np.where(aa, self.health[:, :nA] / self.health_max[:nA], 0.0)
        k = o + 1
        if m.shield_bits_ally:
            out[:, :, k] = np.where(aa, self.shield[:, :nA] / self._smax_safe[:nA], 0.0)
            k += 1
        if tb:
            out[:, :, k:k + tb] = aa[..., None] * self.type_onehot[:nA][None]
        return out

    def get_state(self) -> np.ndarray:
        """SMAC's global state ``float32 [B, state_dim]``: per ally health, weapon cooldown
        (game loops over SMAC's max cooldown of its type), position relative to the map centre
        (over the map size), [shield], [type bits]; per enemy the same without the cooldown; then
        (``state_last_action``) the allies' last actions one-hot.  Dead units are zeros."""
        B, nA, nE = self.num_envs, self.n_allies, self.n_enemies
        m, tb = self.map, self.type_bits
        out = np.zeros((B, self.state_dim), dtype=np.float32)
        rel_x = (self.pos[..., 0] - self.width / 2) / self.width
        rel_y = (self.pos[..., 1] - self.height / 2) / self.height
        al = self.alive
        S = out[:, :nA * self.nf_al_state].reshape(B, nA, self.nf_al_state)
        S[..., 0] = np.where(al[:, :nA], self.health[:, :nA] / self.health_max[:nA], 0.0)
        S[..., 1] = np.where(al[:, :nA], self.cooldown[:, :nA] * LOOPS_PER_SECOND / self.smac_max_cooldown[:nA], 0.0)
        S[..., 2] = np.where(al[:, :nA], rel_x[:, :nA], 0.0)
        S[..., 3] = np.where(al[:, :nA], rel_y[:, :nA], 0.0)
        k = 4
        if m.shield_bits_ally:
            S[..., k] = np.where(al[:, :nA], self.shield[:, :nA] / self._smax_safe[:nA], 0.0)
            k += 1
        if tb:
            S[..., k:k + tb] = al[:, :nA, None] * self.type_onehot[:nA][None]
        o = nA * self.nf_al_state
        S = out[:, o:o + nE * self.nf_en_state].reshape(B, nE, self.nf_en_state)
        S[..., 0] = np.where(al[:, nA:], self.health[:, nA:] / self.health_max[nA:], 0.0)
        S[..., 1] = np.where(al[:, nA:], rel_x[:, nA:], 0.0)
        S[..., 2] = np.where(al[:, nA:], rel_y[:, nA:], 0.0)
        k = 3
        if m.shield_bits_enemy:
            S[..., k] = np.where(al[:, nA:], self.shield[:, nA:] / self._smax_safe[nA:], 0.0)
            k += 1
        if tb:
            S[..., k:k + tb] = al[:, nA:, None] * self.type_onehot[nA:][None]
        o += nE * self.nf_en_state
        if self.state_last_action:
            out[:, o:] = (self.last_action[..., None] == np.arange(self.n_actions)).reshape(B, -1)
        return out

    # ------------------------------------------------------------------ step
    @staticmethod
    def _int_actions(a, shape: tuple[int, int], n: int, what: str) -> np.ndarray:
        acts = np.asarray(a)
        if acts.shape != shape:
            raise ConcordError(f"{what} must have shape {shape}, got {acts.shape}")
        if not np.issubdtype(acts.dtype, np.integer):
            raise ConcordError(f"{what} must be integers in 0..{n - 1}, got dtype {acts.dtype}")
        acts = acts.astype(np.intp, copy=False)
        if (acts.view(np.uintp) >= n).any():  # negatives wrap to huge values
            raise ConcordError(f"{what} must be integers in 0..{n - 1} (no-op, stop, 4 moves, attack enemy j)")
        return acts

    def _enemy_avail(self) -> np.ndarray:
        """The enemies' SMAC masks ``[B, nE, 6 + nA]`` (attack j = ally j), for ``enemy_actions``."""
        nA, nE = self.n_allies, self.n_enemies
        x, y = self.pos[:, nA:, 0], self.pos[:, nA:, 1]
        ea, aa = self.alive[:, nA:], self.alive[:, :nA]
        av = np.zeros((self.num_envs, nE, 6 + nA), dtype=bool)
        half = MOVE_AMOUNT / 2
        av[:, :, NOOP], av[:, :, STOP] = ~ea, ea
        av[:, :, NORTH] = ea & (y + half < self.height)
        av[:, :, SOUTH] = ea & (y - half >= 0)
        av[:, :, EAST] = ea & (x + half < self.width)
        av[:, :, WEST] = ea & (x - half >= 0)
        av[:, :, 6:] = ea[:, :, None] & aa[:, None, :] & (self._d_ae.transpose(0, 2, 1) <= SHOOT_RANGE)
        return av

    def step(self, actions, enemy_actions=None):
        """Advance every battle by one joint action ``actions [B, n_allies]`` (SMAC indices).

        Returns ``(obs, reward, done, info)``: the allies' observations ``[B, n_allies, obs_dim]``
        (None with ``obs=False``), the scaled team reward ``[B]``, ``done [B]``, and ``info`` with
        ``won [B]`` and ``timeout [B]`` (the limit was reached), the effective ``actions`` (after
        unavailable ones became stop / no-op), and, when battles ended, ``episode``: a dict of
        arrays over them (``env_ids``, ``return``, ``won``, ``timeout``, ``length``,
        ``allies_alive``, ``enemies_alive``).
        """
        B, nA, nE, U = self.num_envs, self.n_allies, self.n_enemies, self.n_units
        acts = self._int_actions(actions, (B, nA), self.n_actions, "actions")
        aa0, ea0 = self.alive[:, :nA].copy(), self.alive[:, nA:].copy()
        valid = np.take_along_axis(self._avail, acts[..., None], 2)[..., 0]
        acts = np.where(valid, acts, np.where(aa0, STOP, NOOP))
        live = ~self.ended
        frozen = None
        if not live.all():  # finished battles (auto_reset=False) stay as they ended
            fi = np.flatnonzero(~live)
            frozen = (fi, [a[fi].copy() for a in (self.pos, self.health, self.shield, self.cooldown,
                                                   self.shield_delay, self.alive)])
        else:
            fi = None

        # ---- orders, held for the whole step
        attack = np.zeros((B, U), dtype=bool)
        tgt = np.broadcast_to(self._unit_idx, (B, U)).copy()  # a unit without an attack order "targets" itself
        mvx, mvy = np.zeros((B, U)), np.zeros((B, U))  # move per tick
        a_att = acts >= N_ACTIONS_NO_ATTACK
        attack[:, :nA] = a_att
        tgt[:, :nA] = np.where(a_att, nA + acts - N_ACTIONS_NO_ATTACK, tgt[:, :nA])
        step_len = self.speed * TICK_SECONDS
        mi = np.minimum(acts, N_ACTIONS_NO_ATTACK - 1) * ~a_att  # attack -> 0 (no move)
        mvx[:, :nA], mvy[:, :nA] = MOVE_X[mi] * step_len[:nA], MOVE_Y[mi] * step_len[:nA]
        if enemy_actions is None:
            # scripted: attack the nearest live ally (sticky: keep a live target within sight)
            d = np.where(aa0[:, :, None], self._d_ae, np.inf)  # [B, nA, nE]
            nearest = np.argmin(d, axis=1)
            if self.enemy_sticky:
                cur = self.enemy_target
                dcur = np.take_along_axis(d, np.maximum(cur, 0)[:, None, :], 1)[:, 0]
                keep = (cur >= 0) & (dcur < self.sight[nA:])
                nearest = np.where(keep, cur, nearest)
            attack[:, nA:] = ea0 & aa0.any(1)[:, None]
            tgt[:, nA:] = nearest
            self.enemy_target[:] = np.where(attack[:, nA:], nearest, -1)
            eacts = None
        else:
            eacts = self._int_actions(enemy_actions, (B, nE), 6 + nA, "enemy_actions")
            evalid = np.take_along_axis(self._enemy_avail(), eacts[..., None], 2)[..., 0]
            eacts = np.where(evalid, eacts, np.where(ea0, STOP, NOOP))
            e_att = eacts >= N_ACTIONS_NO_ATTACK
            attack[:, nA:] = e_att
            tgt[:, nA:] = np.where(e_att, eacts - N_ACTIONS_NO_ATTACK, tgt[:, nA:])
            emi = np.minimum(eacts, N_ACTIONS_NO_ATTACK - 1) * ~e_att
            mvx[:, nA:], mvy[:, nA:] = MOVE_X[emi] * step_len[nA:], MOVE_Y[emi] * step_len[nA:]
        if fi is not None:
            attack[fi], mvx[fi], mvy[fi] = False, 0.0, 0.0
        self.last_action[:] = np.where(live[:, None], acts, self.last_action)

        prev_hs = self.health[:, nA:] + self.shield[:, nA:]
        self._run_ticks(attack, tgt, mvx, mvy)

        # ---- outcome
        if frozen is not None:
            fi, saved = frozen
            for a, s in zip((self.pos, self.health, self.shield, self.cooldown, self.shield_delay, self.alive), saved):
                a[fi] = s
        self.timestep += live
        aa, ea = self.alive[:, :nA], self.alive[:, nA:]
        any_a, any_e = aa.any(1), ea.any(1)
        won = ~any_e & any_a & live
        over = (~any_e | ~any_a) & live
        timeout = ~over & live & (self.timestep >= self.episode_limit)
        done = over | timeout | ~live
        delta = (prev_hs - self.health[:, nA:] - self.shield[:, nA:]).sum(1)
        kills = (ea0 & ~ea).sum(1)
        reward = (np.abs(delta + 10.0 * kills) + 200.0 * won) / self._reward_div
        reward = np.where(live, reward, 0.0)
        self.ep_return += reward
        info: dict[str, Any] = {"won": won, "timeout": timeout, "actions": acts}
        if eacts is not None:
            info["enemy_actions"] = eacts
        fresh = done & live
        self.ended |= done
        if fresh.any():
            ids = np.flatnonzero(fresh)
            info["episode"] = {
                "env_ids": ids,
                "return": self.ep_return[ids].copy(),
                "won": won[ids].copy(),
                "timeout": timeout[ids].copy(),
                "length": self.timestep[ids].copy(),
                "allies_alive": aa[ids].sum(1),
                "enemies_alive": ea[ids].sum(1),
            }
            if self.auto_reset:
                self._reset_envs(ids)
        return self._refresh(), reward, done, info

    def _run_ticks(self, attack: np.ndarray, tgt: np.ndarray, mvx: np.ndarray, mvy: np.ndarray) -> None:
        """The 8 game ticks of one step, every battle at once."""
        B, U = self.num_envs, self.n_units
        dt = TICK_SECONDS
        x, y = self.pos[..., 0].copy(), self.pos[..., 1].copy()
        xf, yf = x.reshape(-1), y.reshape(-1)
        health, shield = self.health, self.shield
        cd, delay, alive = self.cooldown, self.shield_delay, self.alive
        alive_f = alive.reshape(-1)
        tflat = (self._flat_rows + tgt).reshape(-1)                       # each unit's target, flat
        reach = self.range + self.radius + self.radius[tgt]               # [B, U]
        blow = self.dmg[self._unit_idx, tgt]                              # damage of one blow on the target
        blows = np.where(attack, self.attacks, 0.0)
        step_len = self.speed * dt
        cdmax, armour, smax = self.cooldown_max, self.armour, self.shield_max
        shields = self.has_shields
        D, prs = self._pair_diff, self._pair_rsum
        prs2 = (prs - OVERLAP_TOLERANCE) ** 2
        pi, pj = self._pairs
        rows_u = self._flat_rows[:, 0]
        n = B * U
        for _ in range(TICKS_PER_STEP):
            np.subtract(cd, dt, out=cd)
            np.maximum(cd, 0.0, out=cd)
            if shields:
                np.subtract(delay, dt, out=delay)
                np.maximum(delay, 0.0, out=delay)
            dx = xf.take(tflat).reshape(B, U) - x
            dy = yf.take(tflat).reshape(B, U) - y
            d = np.sqrt(dx * dx + dy * dy)
            att = attack & alive & alive_f.take(tflat).reshape(B, U)
            inr = d <= reach
            fire = att & inr & (cd <= 0.0)
            appr = att & ~inr
            # movement, from the positions at the start of the tick (units with an attack order
            # have no move vector)
            walk = np.minimum(step_len, d - reach + APPROACH_MARGIN) / np.maximum(d, 1e-12)
            walk *= appr
            vx = dx * walk
            vx += mvx * alive
            vy = dy * walk
            vy += mvy * alive
            # damage, pooled per target (sums in attacker order)
            if fire.any():
                nb = fire * blows                                          # blows landed by each attacker
                raw = np.bincount(tflat, weights=(nb * blow).reshape(-1), minlength=n).reshape(B, U)
                cnt = np.bincount(tflat, weights=nb.reshape(-1), minlength=n).reshape(B, U)
                absorbed = np.minimum(shield, raw)
                shield -= absorbed
                through = raw - absorbed
                through -= armour * cnt
                np.maximum(through, 0.0, out=through)
                np.subtract(health, through, out=health)
                np.maximum(health, 0.0, out=health)
                if shields:
                    delay[raw > 0] = SHIELD_REGEN_DELAY
                np.copyto(cd, cdmax, where=fire)
                np.greater(health, 0.0, out=alive)
            x += vx
            y += vy
            if shields:
                regen = alive & (delay <= 0.0)
                np.copyto(shield, np.minimum(shield + SHIELD_REGEN_RATE * dt, smax), where=regen)
            # overlapping live units are pushed apart (SMAX's rule, over each pair i < j once, for
            # the pairs that overlap by more than OVERLAP_TOLERANCE)
            px, py = x @ D, y @ D                                          # [B, pairs]: x_i - x_j
            d2 = px * px
            d2 += py * py
            close = d2 < prs2
            if close.any():
                bi, pk = np.nonzero(close)
                ui, uj = rows_u[bi] + pi[pk], rows_u[bi] + pj[pk]
                over = prs[pk] / (np.sqrt(d2[bi, pk]) + 1e-6) - 1.0
                over *= alive_f[ui] & alive_f[uj]
                np.maximum(over, 0.0, out=over)
                sx, sy = px[bi, pk] * over / 2, py[bi, pk] * over / 2
                both = np.concatenate((uj, ui))  # a unit's shares summed as the reference sums them
                xf += np.bincount(both, weights=np.concatenate((-sx, sx)), minlength=n)
                yf += np.bincount(both, weights=np.concatenate((-sy, sy)), minlength=n)
            np.clip(x, 0.0, self.width, out=x)
            np.clip(y, 0.0, self.height, out=y)
        shield[~alive] = 0.0
        cd[~alive] = 0.0
        self.pos[..., 0], self.pos[..., 1] = x, y

    # ------------------------------------------------------------------ helpers
    def unit_dicts(self, b: int = 0) -> list[dict]:
        """The units of battle ``b`` as dicts (team, role, type, position, health, shield, cooldown)."""
        out = []
        for i in range(self.n_units):
            ally = i < self.n_allies
            role = ("ai" if i in self.ai_units else "teammate") if ally else "enemy"
            out.append({"unit": i, "team": "ally" if ally else "enemy", "role": role, "type": self.unit_types[i],
                        "pos": (float(self.pos[b, i, 0]), float(self.pos[b, i, 1])),
                        "health": float(self.health[b, i]), "shield": float(self.shield[b, i]),
                        "cooldown": float(self.cooldown[b, i]), "alive": bool(self.alive[b, i])})
        return out

    def render_text(self, b: int = 0, cols: int = 32, rows: int = 32) -> str:
        """A plain-text picture of battle ``b``: AI units as upper-case letters of their type,
        teammates as digits 1.., enemies as lower-case letters; dead units are not drawn."""
        grid = [["." for _ in range(cols)] for _ in range(rows)]
        for i in range(self.n_units):
            if not self.alive[b, i]:
                continue
            c = min(int(self.pos[b, i, 0] / self.width * cols), cols - 1)
            r = rows - 1 - min(int(self.pos[b, i, 1] / self.height * rows), rows - 1)  # north up
            short = UNIT_TYPES[self.unit_types[i]].short
            if i >= self.n_allies:
                ch = short
            elif i in self.ai_units:
                ch = short.upper()
            else:
                ch = str(self.teammate_units.index(i) + 1)
            grid[r][c] = ch
        return "\n".join("".join(r) for r in grid)
