"""The learners' view of the combat maps: AI agents hold some ally units, zoo teammates (agents of
DOP teams trained on the same map) the others.

Each task's teammate is a tuple of policies, one per teammate unit (3m and 2s1z: one unit; 4m: a
pair, such as a poor and an expert agent).  A teammate policy plays its unit with the ally index
that unit had in the team it was trained in, so a DOP team's agent plays "its" unit.

Battles end at different steps: a step's record for the buffers is the allies' observations, the
state, the allies' action-availability masks and a flag saying whether the battle still ran at
that step, as float32; the learners mask the steps after a battle's end out of their targets and
losses (:meth:`CombatTeamEnv.masks`).  With no teammate units (``ai_units`` = every ally) the env
is a plain DOP team's training ground, as used to build the teammates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from concordctl.envs.combat import CombatVecEnv
from concordctl.envs.combat.maps import get_map
from concordctl.errors import ConcordError
from concordctl.teammates.store import PolicyRecord


@dataclass
class CombatTeam:
    """The stream's teammates: ``nets[i][k]`` plays teammate unit k of task i."""

    nets: list[list[torch.nn.Module]]
    ids: list[list[str]]

    def __len__(self) -> int:
        return len(self.nets)

    @classmethod
    def from_records(cls, tasks: Sequence[Sequence[PolicyRecord]], map_name: str, where: str = "stream") -> "CombatTeam":
        m = get_map(map_name)
        probe = CombatVecEnv(m, num_envs=1)
        nets, ids = [], []
        for i, recs in enumerate(tasks):
            if len(recs) != len(m.teammate_units):
                raise ConcordError(f"{where}: task {i + 1} has {len(recs)} teammates; map {m.name} has "
                                   f"{len(m.teammate_units)} teammate unit(s) (ally {list(m.teammate_units)})")
            row = []
            for r in recs:
                if r.layout != m.name:
                    raise ConcordError(f"{where}: teammate {r.id!r} plays {r.layout!r}, the stream plays {m.name!r}")
                arch = r.architecture
                if arch.get("class") != "dop-gru":
                    raise ConcordError(f"{where}: teammate {r.id!r} has architecture {arch.get('class')!r}; "
                                       "combat teammates are dop-gru policies (`concordctl zoo build-combat`)")
                want = {"obs_dim": probe.obs_dim, "n_actions": probe.n_actions, "n_agents": m.n_allies}
                for k, v in want.items():
                    if arch.get(k) != v:
                        raise ConcordError(f"{where}: teammate {r.id!r} has {k} {arch.get(k)}, map {m.name} needs {v}")
                row.append(r.network())
            nets.append(row)
            ids.append([r.id for r in recs])
        return cls(nets, ids)


class CombatTeamEnv:
    """``num_envs`` battles of one map: the AI agents on ``ai_units``, the teammate of env b (task
    ``members[b]``) on the map's teammate units.  Agents are ordered AI agents first, then teammates."""

    metric = "win_rate"

    def __init__(self, map_name: str, num_envs: int, horizon: int, team: CombatTeam | None, seed: int = 0,
                 ai_units: Sequence[int] | None = None, greedy_teammates: bool = False):
        m = get_map(map_name)
        self.map = m
        self.env = CombatVecEnv(m, num_envs=num_envs, seed=seed, auto_reset=False, episode_limit=horizon)
        e = self.env
        self.num_envs, self.horizon, self.team = num_envs, int(horizon), team
        self.ai_units = list(m.ai_units if ai_units is None else ai_units)
        self.tm_units = [u for u in range(m.n_allies) if u not in self.ai_units]
        if team is None and self.tm_units:
            raise ConcordError(f"map {m.name}: units {self.tm_units} need teammates (give a team, or make every "
                               "ally an AI agent)")
        self.n_ai, self.n_teammates, self.n_actions = len(self.ai_units), len(self.tm_units), e.n_actions
        self.obs_dim, self.state_dim = e.obs_dim, e.state_dim
        nA, D, A = e.n_allies, e.obs_dim, e.n_actions
        self._o_state = nA * D
        self._o_avail = self._o_state + e.state_dim
        self._o_valid = self._o_avail + nA * A
        self.record_shape = (self._o_valid + 1,)
        self.code_dtype = np.float32
        self.greedy_teammates = greedy_teammates
        self.members = np.zeros(num_envs, dtype=np.int64)
        self.gen = torch.Generator().manual_seed(seed)
        self._t = 0

    # ------------------------------------------------------------------ episodes
    def reset(self, members: Sequence[int] | np.ndarray) -> None:
        self.members = np.asarray(members, dtype=np.int64)
        assert self.members.shape == (self.num_envs,)
        self.env.reset()
        B = self.num_envs
        self._t = 0
        self._tm_h = [None] * self.n_teammates
        self._tm_prev = np.full((B, self.n_teammates), -1, dtype=np.int64)
        self._ret = np.zeros(B)
        self._won = np.zeros(B, dtype=bool)
        self._len = np.zeros(B, dtype=np.int64)
        self._alive_end = np.zeros(B, dtype=np.int64)

    @property
    def t(self) -> int:
        return self._t

    def record(self) -> np.ndarray:
        """This step's record ``[B, R]``: observations, state, availability masks, running flag."""
        e = self.env
        rec = np.empty((self.num_envs,) + self.record_shape, dtype=np.float32)
        rec[:, :self._o_state] = e._obs.reshape(self.num_envs, -1)
        rec[:, self._o_state:self._o_avail] = e.get_state()
        rec[:, self._o_avail:self._o_valid] = e._avail.reshape(self.num_envs, -1)
        rec[:, self._o_valid] = ~e.ended
        self._rec = rec
        return rec

    def _split(self, records: np.ndarray):
        e = self.env
        lead = records.shape[:-1]
        obs = records[..., :self._o_state].reshape(*lead, e.n_allies, e.obs_dim)
        state = records[..., self._o_state:self._o_avail]
        avail = records[..., self._o_avail:self._o_valid].reshape(*lead, e.n_allies, e.n_actions)
        return obs, state, avail, records[..., self._o_valid]

    def decode(self, records: np.ndarray, timestep=None, who: str = "ai") -> tuple[torch.Tensor, torch.Tensor]:
        """The AI agents' (or, ``who="teammates"``, the teammates') observations ``[..., n, obs_dim]``
        and the states ``[..., state_dim]`` from records ``[..., R]``."""
        obs, state, _, _ = self._split(records)
        units = self.ai_units if who == "ai" else self.tm_units
        return torch.from_numpy(np.ascontiguousarray(obs[..., units, :])), torch.from_numpy(np.ascontiguousarray(state))

    def masks(self, records: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """``valid [...]`` (1.0 while the battle runs) and the AI agents' availability ``bool [..., n_ai, A]``."""
        _, _, avail, valid = self._split(records)
        return torch.from_numpy(np.ascontiguousarray(valid)), torch.from_numpy(avail[..., self.ai_units, :] > 0.5)

    # ------------------------------------------------------------------ stepping
    @torch.no_grad()
    def _teammate_actions(self) -> np.ndarray:
        B = self.num_envs
        out = np.zeros((B, self.n_teammates), dtype=np.int64)
        if not self.n_teammates:
            return out
        e = self.env
        obs = torch.from_numpy(e._obs)
        avail = torch.from_numpy(e._avail)
        present = np.unique(self.members)
        for k, u in enumerate(self.tm_units):
            if self._tm_h[k] is None:
                self._tm_h[k] = torch.zeros(B, self.team.nets[0][k].hidden)
            for m in present:
                idx = np.flatnonzero(self.members == m) if len(present) > 1 else np.arange(B)
                it = torch.from_numpy(idx)
                net = self.team.nets[m][k]
                logits, h = net.step(obs[it, u], torch.from_numpy(self._tm_prev[idx, k]), u, self._tm_h[k][it])
                self._tm_h[k][it] = h
                logits = logits.masked_fill(~avail[it, u], -1e9)
                if self.greedy_teammates:
                    a = logits.argmax(-1)
                else:
                    a = torch.multinomial(torch.softmax(logits, -1), 1, generator=self.gen).squeeze(-1)
                out[idx, k] = a.numpy()
        return out

    def step(self, ai_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Teammates act on the current state, then every battle steps with the AI agents'
        ``ai_actions [B, n_ai]``.  Returns the teammates' actions ``[B, n_teammates]``, the scaled
        SMAC reward ``[B]``, a zero shaped reward, ``done [B]`` and the engine's info; after the
        horizon's last step ``info["episode"]`` summarises every battle (``win_rate`` is 1.0 for a
        won battle, ``sparse_return`` the scaled SMAC return)."""
        e = self.env
        tm = self._teammate_actions()
        joint = np.zeros((self.num_envs, e.n_allies), dtype=np.int64)
        joint[:, self.ai_units] = ai_actions
        joint[:, self.tm_units] = tm
        was_live = ~e.ended
        _, reward, done, info = e.step(joint)
        eff = info["actions"]
        self._tm_prev = eff[:, self.tm_units].copy()
        self._ret += reward
        self._won |= info["won"]
        self._len += was_live
        ended_now = done & was_live
        self._alive_end = np.where(ended_now, e.alive[:, :e.n_allies].sum(1), self._alive_end)
        self._t += 1
        info = dict(info)
        info.pop("episode", None)
        if self._t >= self.horizon or e.ended.all():
            info["episode"] = {"env_ids": np.arange(self.num_envs), "win_rate": self._won.astype(np.float64),
                               "sparse_return": self._ret.copy(), "length": self._len.copy(),
                               "allies_alive": self._alive_end.copy()}
        return tm, reward.astype(np.float32), np.zeros(self.num_envs, dtype=np.float32), done, info

    @staticmethod
    def curve_stats(ep: dict) -> dict:
        return {"train_return": float(np.mean(ep["sparse_return"])), "win_rate": float(np.mean(ep["win_rate"])),
                "episode_length": float(np.mean(ep["length"]))}
