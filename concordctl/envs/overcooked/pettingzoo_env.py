"""A PettingZoo ``ParallelEnv`` that is a thin view over the batched engine with one env."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from concordctl.envs.overcooked.engine import ACTION_NAMES, OvercookedVecEnv

AGENTS = ("chef_0", "chef_1")


class OvercookedParallelEnv(ParallelEnv):
    """Two chefs, one kitchen.  Both receive the team's sparse reward plus, if
    ``shaped_reward_weight`` > 0, that weight times their own shaped reward.  An episode is
    truncated at the horizon (Overcooked has no terminal states).

    ``render_mode="ansi"`` makes ``render()`` return the kitchen as text; ``"human"`` prints it.
    """

    metadata = {"render_modes": ["ansi", "human"], "name": "overcooked_v0", "is_parallelizable": True}

    def __init__(self, layout: str = "coordination_ring", horizon: int = 400, obs: str = "lossless",
                 shaped_reward_weight: float = 0.0, render_mode: str | None = None, **engine_kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.engine = OvercookedVecEnv(layout, num_envs=1, horizon=horizon, obs=obs, auto_reset=False,
                                       **engine_kwargs)
        self.render_mode = render_mode
        self.shaped_reward_weight = float(shaped_reward_weight)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        sample = self.engine.encode(obs)[0, 0]
        high = max(3, int(self.engine.recipe_time.max()))
        self._obs_space = spaces.Box(low=0, high=high, shape=sample.shape, dtype=self.engine.obs_dtype)
        self._act_space = spaces.Discrete(len(ACTION_NAMES))
        self._obs = None

    @functools.lru_cache(maxsize=None)  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[0, i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self.engine.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        joint = np.array([[int(actions[a]) for a in self.possible_agents]], dtype=np.int64)
        obs, reward, done, info = self.engine.step(joint)
        shaped = info["shaped_reward_by_agent"][0]
        rewards = {a: float(reward[0] + self.shaped_reward_weight * shaped[i]) for i, a in enumerate(self.agents)}
        infos = {a: {"sparse_reward": float(info["sparse_reward_by_agent"][0, i]),
                     "shaped_reward": float(shaped[i])} for i, a in enumerate(self.agents)}
        finished = bool(done[0])
        terminations = {a: False for a in self.agents}
        truncations = {a: finished for a in self.agents}
        obs_d = self._obs_dict(obs)
        if finished:
            self.agents = []
        if self.render_mode == "human":
            print(self.render())
        return obs_d, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state: the lossless encoding from chef 0's point of view."""
        return self.engine.encode("lossless")[0, 0]

    def render(self) -> str | None:
        if self.render_mode is None:
            return None
        return self.engine.render_text(0)

    def close(self) -> None:
        pass
