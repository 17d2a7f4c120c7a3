"""Oracle: multi-task DOP told the teammate, in training and at test (the upper reference)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from concordctl.learners.config import CoreConfig, setting
from concordctl.learners.core import Learner, Probe, TestPolicy, runs_of
from concordctl.learners.nets import Actor, ActorParams, DecomposedCritic, TaskCritics, init_actor_params


@dataclass
class OracleConfig(CoreConfig):
    critic_task_input: bool = False  # the critic also sees the teammate's one-hot, as the actor does, so one
    # critic can value two teammates whose best responses conflict (docs/learners.md)
    oracle_actor: str = setting("shared", choices=("shared", "heads", "per_teammate"))  # shared (one actor, told
    # the teammate by a one-hot input) or heads (one trunk, an output layer per teammate) or per_teammate (an
    # actor of its own for every teammate); all of them trained together
    oracle_critic: str = setting("shared", choices=("shared", "per_teammate"))  # shared by all teammates, or
    # per_teammate (a critic of its own for every teammate, with its own optimiser statistics; docs/learners.md)


class Oracle(Learner):
    """Multi-task DOP: every batch plays all teammates at once, and the agent is told the teammate in
    training and at test. With ``oracle_actor: shared`` one actor reads the teammate as a one-hot
    input; with ``heads`` the teammates share the fc and GRU layers and each has an output layer;
    with ``per_teammate`` each has an actor of its own. ``oracle_critic: per_teammate`` gives each
    teammate a critic of its own; with a shared critic, ``critic_task_input`` tells it the teammate.
    All of them learn together from the same shuffled batches."""

    algo = "oracle"
    Config = OracleConfig
    told_identity = True
    multitask = True

    @property
    def per_teammate(self) -> bool:
        """Whether the teammates' actors differ in parameters (an actor or a head per teammate)."""
        return self.cfg.oracle_actor in ("per_teammate", "heads")

    def extra_dim(self) -> int:
        return 0 if self.per_teammate else self.n_tasks

    def build_actor(self) -> None:
        kind = self.cfg.oracle_actor
        if kind == "shared":
            return super().build_actor()
        if kind == "per_teammate":
            self.actors = torch.nn.ModuleList(
                [Actor(self.actor_in, self.cfg.actor_hidden, self.n_actions, self.gen) for _ in range(self.n_tasks)])
            return
        # heads: one trunk (fc1, GRU), an output layer per teammate
        self.actor = Actor(self.actor_in, self.cfg.actor_hidden, self.n_actions, self.gen)
        self.actor.p.pop("fc2__weight")
        self.actor.p.pop("fc2__bias")
        heads = [init_actor_params(self.actor_in, self.cfg.actor_hidden, self.n_actions, self.gen)
                 for _ in range(self.n_tasks)]
        self.heads = torch.nn.ParameterDict({
            "weight": torch.nn.Parameter(torch.stack([h["fc2.weight"] for h in heads])),
            "bias": torch.nn.Parameter(torch.stack([h["fc2.bias"] for h in heads]))})

    def actor_modules(self) -> list[torch.nn.Module]:
        kind = self.cfg.oracle_actor
        return [self.actors] if kind == "per_teammate" else [self.actor, self.heads] if kind == "heads" else [self.actor]

    def modules(self) -> dict[str, torch.nn.Module]:
        kind = self.cfg.oracle_actor
        if kind == "per_teammate":
            return {"actors": self.actors, "critic": self.critic}
        if kind == "heads":
            return {"actor": self.actor, "heads": self.heads, "critic": self.critic}
        return super().modules()

    def actor_params(self, task: int | None = None) -> ActorParams:
        t = self.task if task is None else task
        kind = self.cfg.oracle_actor
        if kind == "per_teammate":
            return self.actors[t].params()
        if kind == "heads":
            return {**self.actor.params(), "fc2.weight": self.heads["weight"][t], "fc2.bias": self.heads["bias"][t]}
        return self.actor.params()

    def onehot(self, members: np.ndarray) -> torch.Tensor:
        """The stream teammates' one-hots ``[B, n_tasks]`` for envs that play ``members``."""
        return F.one_hot(torch.as_tensor(np.asarray(members), dtype=torch.long), self.n_tasks).float()

    def actor_extra(self, members: np.ndarray) -> torch.Tensor | None:
        return None if self.per_teammate else self.onehot(members)

    def actor_groups(self, members: np.ndarray) -> list[tuple[int, np.ndarray | None]]:
        if not self.per_teammate:
            return super().actor_groups(members)
        members = np.asarray(members)
        return [(int(m), np.flatnonzero(members == m)) for m in np.unique(members)]

    def stacked_params(self, actor_of_env: np.ndarray) -> ActorParams:
        """One actor per env (a leading batch axis): env b gets the actor of task ``actor_of_env[b]``."""
        idx = torch.from_numpy(np.asarray(actor_of_env, dtype=np.int64))
        every = [self.actor_params(t) for t in range(self.n_tasks)]
        return {k: torch.stack([p[k] for p in every])[idx] for k in every[0]}

    def rollout_params(self, members: np.ndarray) -> ActorParams:
        if not self.per_teammate:
            return super().rollout_params(members)
        return self.stacked_params(members)

    def test_actors(self, members: np.ndarray) -> tuple[np.ndarray | None, torch.Tensor | None]:
        """``(actor of each env, extra)`` for a test batch whose env b plays player ``members[b]``;
        players ``>= n_tasks`` are teammates outside the stream, whose identity Oracle cannot be told.
        The shared actor (``None`` as the actors) gets the mean one-hot for them; with an actor per
        teammate, their episodes are shared out in turn among the stream teammates' actors (a
        uniform mixture of them)."""
        members = np.asarray(members)
        N = self.n_tasks
        outside = members >= N
        if not self.per_teammate:
            onehot = self.onehot(np.minimum(members, N - 1))
            onehot[torch.from_numpy(outside)] = 1.0 / N
            return None, onehot
        actor = members.copy()
        for m in np.unique(members[outside]):
            where = np.flatnonzero(members == m)
            actor[where] = np.arange(len(where)) % N
        return actor, None

    def test_inputs(self, members: np.ndarray) -> tuple[ActorParams | None, torch.Tensor | None]:
        """``(params, extra)`` for a test batch (see :meth:`test_actors`): with an actor per teammate,
        their parameters stacked per env."""
        actor, extra = self.test_actors(members)
        return (None if actor is None else self.stacked_params(actor)), extra

    def test_policy(self, members: np.ndarray, players: Sequence[str], probe: Probe | None = None) -> TestPolicy:
        """Told the teammate: its one-hot input, or its own actor (see :meth:`test_actors` for
        teammates outside the stream)."""
        actor, extra = self.test_actors(members)
        if actor is None:
            return TestPolicy([(self.actor_params(), 0, len(members))], extra)
        return TestPolicy([(self.actor_params(k), a, b) for k, a, b in runs_of(actor)], extra)

    @property
    def told_critic(self) -> bool:
        """Whether the critic reads the teammate's one-hot (``critic_task_input``, or to pick the
        teammate's own critic with ``oracle_critic: per_teammate``)."""
        return self.cfg.critic_task_input or self.cfg.oracle_critic == "per_teammate"

    def _new_critic(self):
        if self.cfg.oracle_critic != "per_teammate":
            return super()._new_critic()
        # each critic values one teammate's states, so it reads the state alone
        return TaskCritics([DecomposedCritic(self.state_dim, self.n_critic, self.n_actions, self.cfg.critic_hidden,
                                             bf16=self.cfg.resolved().bf16 == "true") for _ in range(self.n_tasks)])

    def critic_extra_dim(self) -> int:
        return self.n_tasks if self.told_critic else 0

    def critic_state(self, state: torch.Tensor, members: np.ndarray) -> torch.Tensor:
        if not self.told_critic:
            return state
        return torch.cat([state, self.onehot(members).to(state.dtype).expand(state.shape[0], -1, -1)], -1)
