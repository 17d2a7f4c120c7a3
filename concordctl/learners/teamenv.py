"""The learners' view of Overcooked: a batch of envs in which the AI agent plays one chef and a zoo
teammate the other.

Every env may have a different teammate (Oracle trains on all of them at once; evaluation plays
every teammate in one batch).  A step's record for the buffers is the engine's cell codes
(:meth:`OvercookedVecEnv.codes`), a few bytes per cell, from which observations are decoded when a
batch is learned from.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.teammates.play import Stillness, Team


class OvercookedTeamEnv:
    """``num_envs`` games: the AI agent in seat ``ai_seat``, the teammate of env b, ``team`` member
    ``members[b]``, in the other seat.

    Agents are ordered AI agents first, then teammates (here one of each).  The observation of
    agent a is the lossless encoding from its own chef's point of view, flattened; the state
    given to the critic's mixer is the AI agent's observation (Overcooked is fully observed).
    """

    n_ai = 1
    n_teammates = 1
    n_actions = 6
    metric = "sparse_return"

    def __init__(self, layout: str, num_envs: int, horizon: int, team: Team, seed: int = 0, ai_seat: int = 0,
                 shaping: dict[str, float] | None = None):
        self.env = OvercookedVecEnv(layout, num_envs=num_envs, horizon=horizon, seed=seed, obs=None,
                                    auto_reset=False, shaping=shaping)
        self.num_envs, self.horizon, self.team = num_envs, horizon, team
        self.ai_seat, self.tm_seat = ai_seat, 1 - ai_seat
        e = self.env
        self.obs_dim = e.width * e.height * 26
        self.state_dim = self.obs_dim
        self.code_dtype = np.int16 if e.num_codes < 2**15 else np.int32
        self.record_shape = (2, e.n_cells)
        self.members = np.zeros(num_envs, dtype=np.int64)
        self._present: np.ndarray | None = None
        self.gen = torch.Generator().manual_seed(seed)
        # teammates with the "unblock if stuck" play rule need to know who has not moved
        self.still = Stillness(num_envs) if team.needs_stillness else None

    def reset(self, members: Sequence[int] | np.ndarray) -> None:
        self.members = np.asarray(members, dtype=np.int64)
        assert self.members.shape == (self.num_envs,)
        self._present = np.unique(self.members)
        self.env.reset()
        if self.still is not None:
            self.still.reset()

    @property
    def t(self) -> int:
        return int(self.env.timestep[0])

    def record(self) -> np.ndarray:
        """This step's compact record ``[B, 2, N]``: the cell codes from both chefs' views."""
        self._codes = self.env.codes()
        return self._codes.astype(self.code_dtype)

    @torch.no_grad()
    def _teammate_actions(self) -> np.ndarray:
        """Every env's teammate acts on the state just recorded: one forward pass per teammate present,
        on that teammate's envs and its own encoding, decoded from the recorded codes of its seat."""
        members = self.members
        out = np.empty(self.num_envs, dtype=np.int64)
        codes = self._codes[:, self.tm_seat]
        present = self._present if self._present is not None else np.unique(members)
        for m in present:
            idx = slice(None) if len(present) == 1 else np.flatnonzero(members == m)
            obs = self.env.decode(codes[idx], self.env.timestep[idx], self.team.encodings[m])
            logits = self.team.nets[m](torch.from_numpy(obs).float())
            out[idx] = self.team.choose(int(m), logits, self.gen, still=self.still, seat=self.tm_seat, idx=idx)
        return out

    def decode(self, records: np.ndarray, timestep: np.ndarray | int,
               who: str = "ai") -> tuple[torch.Tensor, torch.Tensor]:
        """Observations and states from records ``[..., 2, N]``.

        ``who="ai"``: the AI agents' observations ``[..., n_ai, obs_dim]`` and the states
        ``[..., state_dim]`` (here the same numbers: Overcooked is fully observed);
        ``who="teammates"``: the teammates' observations ``[..., n_teammates, obs_dim]`` (twice)."""
        seat = self.ai_seat if who == "ai" else self.tm_seat
        obs = self.env.decode(records[..., seat, :], timestep)  # [..., W, H, C]
        t = torch.from_numpy(obs.reshape(*obs.shape[:-3], 1, -1)).float()
        return t, t[..., 0, :]

    def masks(self, records: np.ndarray) -> tuple[None, None]:
        """Overcooked episodes all run the whole horizon and every action is always available."""
        return None, None

    def curve_stats(self, ep: dict) -> dict:
        return {"train_return": float(np.mean(ep["sparse_return"])),
                "shaped_return": float(np.mean(ep["shaped_return_by_agent"][:, self.ai_seat]))}

    def step(self, ai_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Teammates act, then the env steps with the AI agents' ``ai_actions [B, n_ai]``.

        Returns the teammates' actions ``[B, n_teammates]``, the sparse team reward ``[B]``, the AI
        agents' shaped reward ``[B]``, ``done [B]`` and the engine's info."""
        if self.still is not None:
            self.still.observe(self.env.pos, self.env.ori)
        tm = self._teammate_actions()
        joint = np.empty((self.num_envs, 2), dtype=np.int64)
        joint[:, self.ai_seat] = ai_actions[:, 0]
        joint[:, self.tm_seat] = tm
        if self.still is not None:
            self.still.took(joint)
        _, sparse, done, info = self.env.step(joint)
        shaped = info["shaped_reward_by_agent"][:, self.ai_seat]
        return tm[:, None], sparse, shaped, done, info


def env_info(env) -> dict:
    """The shapes a learner is built for: observation, state and action sizes, and how many AI agents
    and teammates play."""
    return {"obs_dim": env.obs_dim, "state_dim": env.state_dim, "n_ai": env.n_ai, "n_teammates": env.n_teammates,
            "n_actions": env.n_actions}
