"""Many zoo members playing at once on the batched engine.

A :class:`Team` holds several policy networks; ``act`` chooses an action for one chef seat in
every env of a batch, where different envs may be played by different members (evaluation and
multi-task training need that).  The loop is over members, never over envs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked.engine import ACTION_NAMES, EVENT_NAMES, HSP_EVENT_NAMES
from concordctl.zoo.policies import PolicyNet
from concordctl.zoo.store import PolicyRecord


class Team:
    """Policy networks (with the encoding each one reads) that act for batches of envs."""

    def __init__(self, nets: Sequence[PolicyNet], encodings: Sequence[str]):
        if len(nets) != len(encodings):
            raise ValueError("one encoding per network")
        self.nets = [n.eval() for n in nets]
        self.encodings = list(encodings)

    @classmethod
    def from_records(cls, records: Sequence[PolicyRecord]) -> "Team":
        return cls([r.network() for r in records], [r.encoding for r in records])

    def __len__(self) -> int:
        return len(self.nets)

    @torch.no_grad()
    def act(self, encode: Callable[[str], np.ndarray], seat: int, members: np.ndarray,
            generator: torch.Generator, greedy: bool = False) -> np.ndarray:
        """Actions ``[B]`` for chef ``seat``; env b is played by member ``members[b]``.

        ``encode(kind)`` returns the batch's observations ``[B, 2, W, H, C]`` in that encoding
        (called once per encoding the members need).
        """
        members = np.asarray(members)
        actions = np.empty(members.shape[0], dtype=np.int64)
        cache: dict[str, np.ndarray] = {}
        for m in np.unique(members):
            idx = np.flatnonzero(members == m)
            kind = self.encodings[m]
            if kind not in cache:
                cache[kind] = encode(kind)
            obs = torch.from_numpy(np.ascontiguousarray(cache[kind][idx, seat], dtype=np.float32))
            logits = self.nets[m](obs)
            if greedy:
                a = logits.argmax(-1)
            else:
                a = torch.multinomial(torch.softmax(logits, -1), 1, generator=generator).squeeze(-1)
            actions[idx] = a.numpy()
        return actions


@dataclass
class PlayResult:
    """Per-episode results of a batch of games (``[E]`` episodes, chefs in the last axis)."""

    sparse_return: np.ndarray  # [E]
    shaped_return: np.ndarray  # [E, 2]
    event_counts: np.ndarray  # [E, 2, 25]
    hsp_event_counts: np.ndarray  # [E, 2, 19]
    action_counts: np.ndarray  # [E, 2, 6]
    pair: np.ndarray  # [E, 2]: the members that played the two chefs

    def stats(self) -> dict:
        """Summary statistics of the kind stored in a zoo entry."""
        acts = self.action_counts.sum(axis=(0, 1)).astype(float)
        return {
            "sparse_return": {"mean": float(self.sparse_return.mean()), "std": float(self.sparse_return.std()),
                              "episodes": int(self.sparse_return.size)},
            "events_per_episode": {n: self.event_counts[:, :, i].mean(0).tolist() for i, n in enumerate(EVENT_NAMES)
                                   if self.event_counts[:, :, i].any()},
            "hsp_events_per_episode": {n: self.hsp_event_counts[:, :, i].mean(0).tolist()
                                       for i, n in enumerate(HSP_EVENT_NAMES) if self.hsp_event_counts[:, :, i].any()},
            "action_distribution": dict(zip(ACTION_NAMES, (acts / max(acts.sum(), 1)).tolist())),
        }


def play(layout: str, team0: Team, members0: np.ndarray, team1: Team, members1: np.ndarray,
         horizon: int = 400, seed: int = 0, greedy: bool = False) -> PlayResult:
    """One episode in each of ``len(members0)`` envs: chef 0 played by ``team0`` member
    ``members0[b]``, chef 1 by ``team1`` member ``members1[b]``.  Deterministic for a seed."""
    members0, members1 = np.asarray(members0), np.asarray(members1)
    B = members0.shape[0]
    env = OvercookedVecEnv(layout, num_envs=B, horizon=horizon, seed=seed, obs=None, auto_reset=False)
    gen = torch.Generator().manual_seed(seed)
    action_counts = np.zeros((B, 2, len(ACTION_NAMES)), dtype=np.int64)
    for _ in range(horizon):
        encoded: dict[str, np.ndarray] = {}

        def encode(kind: str) -> np.ndarray:
            if kind not in encoded:
                encoded[kind] = env.encode(kind)
            return encoded[kind]

        a0 = team0.act(encode, 0, members0, gen, greedy)
        a1 = team1.act(encode, 1, members1, gen, greedy)
        joint = np.stack([a0, a1], axis=1)
        np.add.at(action_counts, (np.arange(B)[:, None], np.arange(2)[None, :], joint), 1)
        _, _, done, info = env.step(joint)
    ep = info["episode"]
    order = np.argsort(ep["env_ids"])
    return PlayResult(ep["sparse_return"][order], ep["shaped_return_by_agent"][order], ep["event_counts"][order],
                      ep["hsp_event_counts"][order], action_counts, np.stack([members0, members1], axis=1))


def self_play(layout: str, team: Team, member: int, episodes: int = 16, horizon: int = 400, seed: int = 0,
              greedy: bool = False) -> PlayResult:
    """``episodes`` games of a member with itself."""
    m = np.full(episodes, member)
    return play(layout, team, m, team, m, horizon, seed, greedy)
