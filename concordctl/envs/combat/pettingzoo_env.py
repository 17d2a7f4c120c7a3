"""A PettingZoo ``ParallelEnv`` that is a thin view over the combat simulator with one battle."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from concordctl.envs.combat.engine import CombatVecEnv


class CombatParallelEnv(ParallelEnv):
    """The ally units of one battle as agents, named by role: ``ai_0, ai_1, ...`` for the units
    the AI agents control and ``teammate_0, ...`` for the teammates' (``agent_units`` maps each
    name to its unit index; ``possible_agents`` is in unit order).

    Each observation is a dict: ``observation`` (SMAC's features, ``float32 [obs_dim]``) and
    ``action_mask`` (``int8 [n_actions]``), as PettingZoo recommends; ``infos`` carry the mask too.
    Every agent gets the team reward.  A unit that dies is terminated (and leaves ``agents``);
    when the battle is over all remaining agents terminate, and at the episode limit they are
    truncated.  ``infos[agent]["won"]`` says whether the battle was won, on the last step.
    ``state()`` is SMAC's global state.  ``render_mode="ansi"`` makes ``render()`` return the
    battlefield as text; ``"human"`` prints it.
    """

    metadata = {"render_modes": ["ansi", "human"], "name": "concord_combat_v0", "is_parallelizable": True}

    def __init__(self, map_name: str = "3m", render_mode: str | None = None, **engine_kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        engine_kwargs.pop("auto_reset", None)
        self.engine = CombatVecEnv(map_name, num_envs=1, auto_reset=False, **engine_kwargs)
        e = self.engine
        self.render_mode = render_mode
        names = []
        for i in range(e.n_allies):
            if i in e.ai_units:
                names.append(f"ai_{e.ai_units.index(i)}")
            else:
                names.append(f"teammate_{e.teammate_units.index(i)}")
        self.possible_agents = names
        self.agent_units = {a: i for i, a in enumerate(names)}
        self.agents: list[str] = []
        self._obs_space = spaces.Dict({
            "observation": spaces.Box(low=-1.0, high=1.0, shape=(e.obs_dim,), dtype=np.float32),
            "action_mask": spaces.Box(low=0, high=1, shape=(e.n_actions,), dtype=np.int8),
        })
        self._act_space = spaces.Discrete(e.n_actions)
        self.state_space = spaces.Box(low=-1.0, high=1.0, shape=(e.state_dim,), dtype=np.float32)

    @functools.lru_cache(maxsize=None)  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    def _views(self, obs: np.ndarray, agents: list[str]):
        masks = self.engine.avail_actions()[0].astype(np.int8)
        out = {a: {"observation": obs[0, self.agent_units[a]], "action_mask": masks[self.agent_units[a]]}
               for a in agents}
        infos = {a: {"action_mask": masks[self.agent_units[a]]} for a in agents}
        return out, infos

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self.engine.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return self._views(obs, self.agents)

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        e = self.engine
        joint = np.zeros((1, e.n_allies), dtype=np.int64)  # absent (dead) agents: no-op
        for a in self.agents:
            joint[0, self.agent_units[a]] = int(actions[a])
        obs, reward, done, info = e.step(joint)
        before = self.agents
        finished, timeout = bool(done[0]), bool(info["timeout"][0])
        alive = e.alive[0]
        terminations = {a: (finished and not timeout) or not alive[self.agent_units[a]] for a in before}
        truncations = {a: timeout and alive[self.agent_units[a]] for a in before}
        rewards = {a: float(reward[0]) for a in before}
        obs_d, infos = self._views(obs, before)
        if finished:
            for a in before:
                infos[a]["won"] = bool(info["won"][0])
        self.agents = [a for a in before if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            print(self.render())
        return obs_d, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self.engine.get_state()[0]

    def render(self) -> str | None:
        if self.render_mode is None:
            return None
        return self.engine.render_text(0)

    def close(self) -> None:
        pass
