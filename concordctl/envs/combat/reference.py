"""The same combat rules for one battle, in plain Python: a loop over units, ticks and pairs.

It is the executable specification of :class:`concordctl.envs.combat.engine.CombatVecEnv` (whose
docstring states the rules): ``tests/test_combat.py`` loads a batch's battles into it, steps both
with the same actions and compares states, rewards, masks, observations and global states, and
``concordctl env bench`` times it against the batched simulator (combat has no external
reference implementation to compare with).  It is written for clarity, not speed.
"""

from __future__ import annotations

import math
import random

from concordctl.envs.combat.engine import APPROACH_MARGIN, N_ACTIONS_NO_ATTACK, NOOP, OVERLAP_TOLERANCE, STOP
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
)

MOVES = {2: (0.0, 1.0), 3: (0.0, -1.0), 4: (1.0, 0.0), 5: (-1.0, 0.0)}


class ReferenceCombat:
    """One battle of ``map_name``; the state is plain lists, allies first."""

    def __init__(self, map_name: str | CombatMap, seed: int = 0, episode_limit: int | None = None,
                 obs_last_action: bool = False, state_last_action: bool = True, enemy_sticky: bool = False,
                 reward_scale_rate: float = 20.0):
        m = self.map = get_map(map_name)
        self.nA, self.nE = m.n_allies, m.n_enemies
        self.U = self.nA + self.nE
        self.n_actions = m.n_actions
        self.types = list(m.allies + m.enemies)
        self.stats = [UNIT_TYPES[t] for t in self.types]
        self.limit = episode_limit or m.episode_limit
        self.obs_last_action, self.state_last_action = obs_last_action, state_last_action
        self.enemy_sticky = enemy_sticky
        self.reward_div = m.max_reward / reward_scale_rate
        self.shields = any(s.shield > 0 for s in self.stats)
        self.type_bits = m.unit_type_bits
        self.rng = random.Random(seed)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        m, j = self.map, self.map.jitter
        self.x, self.y = [0.0] * self.U, [0.0] * self.U
        for lo, n, (cx, cy) in ((0, self.nA, m.ally_centre), (self.nA, self.nE, m.enemy_centre)):
            for k in range(n):
                self.x[lo + k] = cx + self.rng.uniform(-j, j)
                self.y[lo + k] = cy + (k - (n - 1) / 2) * m.spacing + self.rng.uniform(-j, j)
        self.health = [float(s.health) for s in self.stats]
        self.shield = [float(s.shield) for s in self.stats]
        self.cooldown = [0.0] * self.U
        self.delay = [0.0] * self.U
        self.alive = [True] * self.U
        self.t = 0
        self.last_action = [-1] * self.nA
        self.enemy_target = [-1] * self.nE
        self.ended = False

    def load(self, env, b: int) -> None:
        """Copy battle ``b`` of a :class:`CombatVecEnv` of the same map."""
        self.x = [float(v) for v in env.pos[b, :, 0]]
        self.y = [float(v) for v in env.pos[b, :, 1]]
        self.health = [float(v) for v in env.health[b]]
        self.shield = [float(v) for v in env.shield[b]]
        self.cooldown = [float(v) for v in env.cooldown[b]]
        self.delay = [float(v) for v in env.shield_delay[b]]
        self.alive = [bool(v) for v in env.alive[b]]
        self.t = int(env.timestep[b])
        self.last_action = [int(v) for v in env.last_action[b]]
        self.enemy_target = [int(v) for v in env.enemy_target[b]]
        self.ended = bool(env.ended[b])

    def dist(self, i: int, j: int) -> float:
        dx, dy = self.x[j] - self.x[i], self.y[j] - self.y[i]
        return math.sqrt(dx * dx + dy * dy)

    # ------------------------------------------------------------------ SMAC views
    def _avail_unit(self, i: int, foes: range) -> list[int]:
        if not self.alive[i]:
            return [1] + [0] * (N_ACTIONS_NO_ATTACK - 1 + len(foes))
        h = MOVE_AMOUNT / 2
        W, H = self.map.width, self.map.height
        x, y = self.x[i], self.y[i]
        av = [0, 1, int(y + h < H), int(y - h >= 0), int(x + h < W), int(x - h >= 0)]
        av += [int(self.alive[j] and self.dist(i, j) <= SHOOT_RANGE) for j in foes]
        return av

    def avail(self) -> list[list[int]]:
        return [self._avail_unit(i, range(self.nA, self.U)) for i in range(self.nA)]

    def enemy_avail(self) -> list[list[int]]:
        return [self._avail_unit(i, range(self.nA)) for i in range(self.nA, self.U)]

    def _type_bits(self, i: int) -> list[float]:
        if not self.type_bits:
            return []
        bits = [0.0] * self.type_bits
        bits[self.map.unit_types.index(self.types[i])] = 1.0
        return bits

    def _shield_feat(self, i: int, present: int) -> list[float]:
        if not present:
            return []
        smax = self.stats[i].shield
        return [self.shield[i] / smax if smax > 0 else 0.0]

    def observe(self) -> list[list[float]]:
        m = self.map
        av = self.avail()
        out = []
        for i in range(self.nA):
            nf_en = 5 + m.shield_bits_enemy + self.type_bits
            nf_al = 5 + m.shield_bits_ally + self.type_bits + (self.n_actions if self.obs_last_action else 0)
            if not self.alive[i]:
                out.append([0.0] * (4 + self.nE * nf_en + (self.nA - 1) * nf_al + 1 + m.shield_bits_ally + self.type_bits))
                continue
            sight = self.stats[i].sight
            o = [float(v) for v in av[i][2:6]]
            for e in range(self.nE):
                j = self.nA + e
                d = self.dist(i, j)
                if self.alive[j] and d < sight:
                    o += [float(av[i][N_ACTIONS_NO_ATTACK + e]), d / sight, (self.x[j] - self.x[i]) / sight,
                          (self.y[j] - self.y[i]) / sight, self.health[j] / self.stats[j].health]
                    o += self._shield_feat(j, m.shield_bits_enemy) + self._type_bits(j)
                else:
                    o += [0.0] * nf_en
            for j in range(self.nA):
                if j == i:
                    continue
                d = self.dist(i, j)
                if self.alive[j] and d < sight:
                    o += [1.0, d / sight, (self.x[j] - self.x[i]) / sight, (self.y[j] - self.y[i]) / sight,
                          self.health[j] / self.stats[j].health]
                    o += self._shield_feat(j, m.shield_bits_ally) + self._type_bits(j)
                    if self.obs_last_action:
                        o += [float(self.last_action[j] == a) for a in range(self.n_actions)]
                else:
                    o += [0.0] * nf_al
            o += [self.health[i] / self.stats[i].health] + self._shield_feat(i, m.shield_bits_ally) + self._type_bits(i)
            out.append(o)
        return out

    def state(self) -> list[float]:
        m = self.map
        W, H = m.width, m.height
        s: list[float] = []
        for i in range(self.nA):
            if self.alive[i]:
                s += [self.health[i] / self.stats[i].health,
                      self.cooldown[i] * LOOPS_PER_SECOND / self.stats[i].smac_max_cooldown,
                      (self.x[i] - W / 2) / W, (self.y[i] - H / 2) / H]
                s += self._shield_feat(i, m.shield_bits_ally) + self._type_bits(i)
            else:
                s += [0.0] * (4 + m.shield_bits_ally + self.type_bits)
        for i in range(self.nA, self.U):
            if self.alive[i]:
                s += [self.health[i] / self.stats[i].health, (self.x[i] - W / 2) / W, (self.y[i] - H / 2) / H]
                s += self._shield_feat(i, m.shield_bits_enemy) + self._type_bits(i)
            else:
                s += [0.0] * (3 + m.shield_bits_enemy + self.type_bits)
        if self.state_last_action:
            for a in self.last_action:
                s += [float(a == k) for k in range(self.n_actions)]
        return s

    # ------------------------------------------------------------------ step
    def step(self, actions, enemy_actions=None) -> dict:
        """One step; returns a dict with ``reward``, ``done``, ``won``, ``timeout``, ``actions``."""
        nA, U = self.nA, self.U
        if self.ended:
            return {"reward": 0.0, "done": True, "won": False, "timeout": False, "actions": list(actions)}
        av = self.avail()
        acts = [a if av[i][a] else (STOP if self.alive[i] else NOOP) for i, a in enumerate(actions)]
        self.last_action = list(acts)
        attack, tgt = [False] * U, list(range(U))
        mvx, mvy = [0.0] * U, [0.0] * U
        for i, a in enumerate(acts):
            if a >= N_ACTIONS_NO_ATTACK:
                attack[i], tgt[i] = True, nA + a - N_ACTIONS_NO_ATTACK
            elif a in MOVES:
                step_len = self.stats[i].speed * TICK_SECONDS
                mvx[i], mvy[i] = MOVES[a][0] * step_len, MOVES[a][1] * step_len
        any_ally = any(self.alive[:nA])
        if enemy_actions is None:
            for e in range(self.nE):
                j = nA + e
                best, bd = 0, math.inf
                for a in range(nA):
                    d = self.dist(a, j) if self.alive[a] else math.inf
                    if d < bd:
                        best, bd = a, d
                cur = self.enemy_target[e]
                if self.enemy_sticky and cur >= 0 and self.alive[cur] and self.dist(cur, j) < self.stats[j].sight:
                    best = cur
                attack[j] = self.alive[j] and any_ally
                tgt[j] = best if attack[j] else j
                self.enemy_target[e] = best if attack[j] else -1
        else:
            eav = self.enemy_avail()
            for e, a in enumerate(enemy_actions):
                j = nA + e
                a = a if eav[e][a] else (STOP if self.alive[j] else NOOP)
                if a >= N_ACTIONS_NO_ATTACK:
                    attack[j], tgt[j] = True, a - N_ACTIONS_NO_ATTACK
                elif a in MOVES:
                    step_len = self.stats[j].speed * TICK_SECONDS
                    mvx[j], mvy[j] = MOVES[a][0] * step_len, MOVES[a][1] * step_len
        enemies_alive0 = self.alive[nA:]
        prev_hs = [self.health[j] + self.shield[j] for j in range(nA, U)]
        for _ in range(TICKS_PER_STEP):
            self._tick(attack, tgt, mvx, mvy)
        for i in range(U):
            if not self.alive[i]:
                self.shield[i] = self.cooldown[i] = 0.0
        self.t += 1
        any_a, any_e = any(self.alive[:nA]), any(self.alive[nA:])
        won = (not any_e) and any_a
        over = (not any_e) or (not any_a)
        timeout = (not over) and self.t >= self.limit
        delta = sum(prev_hs[k] - self.health[nA + k] - self.shield[nA + k] for k in range(self.nE))
        kills = sum(1 for k in range(self.nE) if enemies_alive0[k] and not self.alive[nA + k])
        reward = (abs(delta + 10.0 * kills) + 200.0 * won) / self.reward_div
        self.ended = over or timeout
        return {"reward": reward, "done": self.ended, "won": won, "timeout": timeout, "actions": acts}

    def _tick(self, attack, tgt, mvx, mvy) -> None:
        U, dt = self.U, TICK_SECONDS
        st = self.stats
        for i in range(U):
            self.cooldown[i] = max(self.cooldown[i] - dt, 0.0)
            if self.shields:
                self.delay[i] = max(self.delay[i] - dt, 0.0)
        # decisions, all from the state at the start of the tick
        fire, vx, vy = [False] * U, [0.0] * U, [0.0] * U
        for i in range(U):
            t = tgt[i]
            dx, dy = self.x[t] - self.x[i], self.y[t] - self.y[i]
            d = math.sqrt(dx * dx + dy * dy)
            reach = st[i].range + st[i].radius + st[t].radius
            att = attack[i] and self.alive[i] and self.alive[t]
            if att and d <= reach:
                fire[i] = self.cooldown[i] <= 0.0
            elif att:
                walk = min(st[i].speed * dt, d - reach + APPROACH_MARGIN) / max(d, 1e-12)
                vx[i], vy[i] = dx * walk, dy * walk
            if self.alive[i]:
                vx[i] += mvx[i]
                vy[i] += mvy[i]
        # damage, pooled per target
        raw, cnt = [0.0] * U, [0.0] * U
        for i in range(U):
            if fire[i]:
                t = tgt[i]
                raw[t] += st[i].attacks * st[i].damage_against(st[t])
                cnt[t] += st[i].attacks
        if any(fire):
            for j in range(U):
                absorbed = min(self.shield[j], raw[j])
                self.shield[j] -= absorbed
                through = max(raw[j] - absorbed - st[j].armour * cnt[j], 0.0)
                self.health[j] = max(self.health[j] - through, 0.0)
                if self.shields and raw[j] > 0:
                    self.delay[j] = SHIELD_REGEN_DELAY
                if fire[j]:
                    self.cooldown[j] = st[j].cooldown
                self.alive[j] = self.health[j] > 0.0
        for i in range(U):
            self.x[i] += vx[i]
            self.y[i] += vy[i]
            if self.shields and self.alive[i] and self.delay[i] <= 0.0:
                self.shield[i] = min(self.shield[i] + SHIELD_REGEN_RATE * dt, float(st[i].shield))
        # push overlapping live units apart
        sx, sy = [0.0] * U, [0.0] * U
        for i in range(U):
            for j in range(i + 1, U):
                px, py = self.x[i] - self.x[j], self.y[i] - self.y[j]
                d2 = px * px + py * py
                rsum = st[i].radius + st[j].radius
                if d2 < (rsum - OVERLAP_TOLERANCE) ** 2 and self.alive[i] and self.alive[j]:
                    over = max(rsum / (math.sqrt(d2) + 1e-6) - 1.0, 0.0)
                    sx[i] += px * over / 2
                    sy[i] += py * over / 2
                    sx[j] -= px * over / 2
                    sy[j] -= py * over / 2
        for i in range(U):
            self.x[i] = min(max(self.x[i] + sx[i], 0.0), self.map.width)
            self.y[i] = min(max(self.y[i] + sy[i], 0.0), self.map.height)
