"""Many zoo members playing at once on the batched engine.

A :class:`Team` holds several policy networks; ``act`` chooses an action for one chef seat in
every env of a batch, where different envs may be played by different members (evaluation and
multi-task training need that).  The loop is over members, never over envs.

A member may carry **play-time rules** (:class:`PlayRules`, stored in its policy record's
provenance under ``play``), the two rules Carroll et al. 2019 play their behaviour-cloned agents
with: ``no_waits`` samples with STAY removed and the other actions' probabilities renormalised;
``unstuck_after: k`` makes a chef whose position and orientation have not changed for ``k`` steps
take a random move (a move it has not tried since it last changed, weighted by the policy's own
probabilities of the moves; uniform where those are all zero).  Keeping track of who has not moved
needs the game's positions: :class:`Stillness`, which :func:`play` and the learners' team env
update every step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked.engine import ACTION_NAMES, EVENT_NAMES, HSP_EVENT_NAMES, STAY
from concordctl.errors import ConcordError
from concordctl.teammates.policies import PolicyNet
from concordctl.teammates.store import PolicyRecord

N_MOVES = 4  # north, south, east, west: the first four actions


@dataclass(frozen=True)
class PlayRules:
    """How a member turns its policy's probabilities into actions, beyond sampling them.

    ``no_waits``: STAY is never chosen (its probability is set to 0 and the rest renormalised;
    greedy play takes the best action other than STAY).  ``unstuck_after``: a chef whose position
    and orientation have not changed for that many steps takes a random move; 0 is off.
    """

    no_waits: bool = False
    unstuck_after: int = 0

    @property
    def active(self) -> bool:
        return self.no_waits or self.unstuck_after > 0

    def to_dict(self) -> dict[str, Any]:
        return {"no_waits": bool(self.no_waits), "unstuck_after": int(self.unstuck_after)}

    @classmethod
    def from_dict(cls, d: Any, where: str = "policy") -> "PlayRules":
        """The rules of a record's ``provenance["play"]``; None or absent means no rules."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise ConcordError(f"{where}: provenance 'play' must be an object with no_waits and unstuck_after")
        unknown = sorted(set(d) - {"no_waits", "unstuck_after"})
        if unknown:
            raise ConcordError(f"{where}: provenance 'play' has unknown field {unknown[0]!r}; allowed: no_waits, "
                               "unstuck_after")
        nw, k = d.get("no_waits", False), d.get("unstuck_after", 0)
        if not isinstance(nw, bool):
            raise ConcordError(f"{where}: play.no_waits must be true or false, got {nw!r}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ConcordError(f"{where}: play.unstuck_after must be an integer >= 0 (0: off), got {k!r}")
        return cls(nw, k)


#: the rules of Carroll et al. 2019's BC agents, the default of the zoo's BC proxies
CARROLL_RULES = PlayRules(no_waits=True, unstuck_after=3)


def rules_of(record: PolicyRecord) -> PlayRules:
    """A record's play-time rules (none for a record without ``provenance["play"]``, e.g. an old zoo's)."""
    return PlayRules.from_dict(record.provenance.get("play"), f"policy {record.id}")


class Stillness:
    """For every env and chef: how many steps its position and orientation have not changed
    (``still [B, 2]``), and which moves it took since they last changed (``tried [B, 2, 4]``).

    Call :meth:`observe` with the positions and orientations of the state about to be acted on,
    every step, and :meth:`took` with the actions chosen."""

    def __init__(self, num_envs: int):
        self.still = np.zeros((num_envs, 2), dtype=np.int64)
        self.tried = np.zeros((num_envs, 2, N_MOVES), dtype=bool)
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self.still[:] = 0
        self.tried[:] = False
        self._last = None

    def observe(self, pos: np.ndarray, ori: np.ndarray) -> None:
        pos, ori = np.asarray(pos), np.asarray(ori)
        if self._last is not None:
            same = (pos == self._last[0]) & (ori == self._last[1])
            self.still = np.where(same, self.still + 1, 0)
            self.tried[~same] = False
        self._last = (pos.copy(), ori.copy())

    def took(self, actions: np.ndarray) -> None:
        """``actions [B, 2]`` chosen on the state last observed."""
        b, seat = np.nonzero(np.asarray(actions) < N_MOVES)
        self.tried[b, seat, np.asarray(actions)[b, seat]] = True


class Team:
    """Policy networks (with the encoding each one reads, and optional play-time rules) that act
    for batches of envs."""

    def __init__(self, nets: Sequence[PolicyNet], encodings: Sequence[str],
                 rules: Sequence[PlayRules | None] | None = None):
        if len(nets) != len(encodings):
            raise ValueError("one encoding per network")
        if rules is not None and len(rules) != len(nets):
            raise ValueError("one set of play rules (or None) per network")
        self.nets = [n.eval() for n in nets]
        self.encodings = list(encodings)
        self.rules = [r or PlayRules() for r in (rules or [None] * len(nets))]

    @classmethod
    def from_records(cls, records: Sequence[PolicyRecord]) -> "Team":
        return cls([r.network() for r in records], [r.encoding for r in records], [rules_of(r) for r in records])

    @property
    def needs_stillness(self) -> bool:
        return any(r.unstuck_after > 0 for r in self.rules)

    def choose(self, member: int, logits: torch.Tensor, generator: torch.Generator, greedy: bool = False,
               still: Stillness | None = None, seat: int = 0, idx: np.ndarray | slice | None = None) -> np.ndarray:
        """Actions of ``member`` from its ``logits [n, 6]`` for envs ``idx`` of chef ``seat``, by its
        rules (``still`` is needed for ``unstuck_after``; without it that rule is not applied)."""
        rules = self.rules[member]
        if rules.no_waits:
            logits = logits.clone()
            logits[:, STAY] = -torch.inf
        if greedy:
            a = logits.argmax(-1)
        else:
            a = torch.multinomial(torch.softmax(logits, -1), 1, generator=generator).squeeze(-1)
        a = a.numpy()
        if rules.unstuck_after > 0 and still is not None:
            rows = slice(None) if idx is None else idx
            stuck = np.flatnonzero(still.still[rows, seat] >= rules.unstuck_after)
            if stuck.size:
                p = torch.softmax(logits[stuck, :N_MOVES].double(), -1)
                p[torch.from_numpy(still.tried[rows, seat][stuck])] = 0.0
                empty = p.sum(-1) <= 0
                if empty.any():  # the policy gives the untried moves no mass, or every move was tried
                    untried = torch.from_numpy(~still.tried[rows, seat][stuck]).double()
                    p[empty] = torch.where(untried[empty].sum(-1, keepdim=True) > 0, untried[empty],
                                           torch.ones_like(untried[empty]))
                a = a.copy()
                a[stuck] = torch.multinomial(p, 1, generator=generator).squeeze(-1).numpy()
        return a

    def __len__(self) -> int:
        return len(self.nets)

    @torch.no_grad()
    def act(self, encode: Callable[[str], np.ndarray], seat: int, members: np.ndarray,
            generator: torch.Generator, greedy: bool = False, still: Stillness | None = None) -> np.ndarray:
        """Actions ``[B]`` for chef ``seat``; env b is played by member ``members[b]``.

        ``encode(kind)`` returns the batch's observations ``[B, 2, W, H, C]`` in that encoding
        (called once per encoding the members need); ``still`` (the batch's :class:`Stillness`)
        lets members with ``unstuck_after`` apply that rule.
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
            actions[idx] = self.choose(int(m), self.nets[m](obs), generator, greedy, still, seat, idx)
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
    still = Stillness(B) if team0.needs_stillness or team1.needs_stillness else None
    for _ in range(horizon):
        if still is not None:
            still.observe(env.pos, env.ori)
        encoded: dict[str, np.ndarray] = {}

        def encode(kind: str) -> np.ndarray:
            if kind not in encoded:
                encoded[kind] = env.encode(kind)
            return encoded[kind]

        a0 = team0.act(encode, 0, members0, gen, greedy, still)
        a1 = team1.act(encode, 1, members1, gen, greedy, still)
        joint = np.stack([a0, a1], axis=1)
        if still is not None:
            still.took(joint)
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
