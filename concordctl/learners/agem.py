"""A-GEM, averaged gradient episodic memory (Chaudhry et al. 2019), on the actor: an actor step may
not raise the loss on an episodic memory of earlier teammates' episodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from concordctl.learners.config import CoreConfig, setting, size
from concordctl.learners.core import Batch, EpisodeBuffer, Learner, StepContext

_FIELDS = ("records", "ai_actions", "tm_actions", "reward", "sparse", "members")


@dataclass
class AGEMConfig(CoreConfig):
    agem_memory_episodes: int = setting(64, size(100_000))  # episodes kept per earlier teammate
    agem_batch_episodes: int = setting(4, size(100_000))  # memory episodes each reference gradient is taken on


class AGEM(Learner):
    """After each teammate, ``agem_memory_episodes`` of its episodes join the memory.  At every
    actor step of a later teammate, ``g_ref`` is the gradient of the memory's loss (the negative
    log-likelihood, under the current actor, of the actions the agent took in
    ``agem_batch_episodes`` memory episodes); when the step's gradient ``g`` has ``g . g_ref < 0``
    it is replaced by ``g - (g . g_ref / g_ref . g_ref) g_ref`` (so, to first order, the memory's
    loss does not rise), before clipping and the optimiser's step."""

    algo = "agem"
    Config = AGEMConfig
    after_task_name = "keeping memory episodes"
    after_task_part = "agem_memory"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.memory: Batch | None = None
        self.steps = self.projected = 0  # this teammate's actor steps and how many were projected

    def before_task(self, task: int) -> None:
        super().before_task(task)
        self.steps = self.projected = 0

    def before_actor_update(self, ctx: StepContext) -> None:
        if self.memory is None:
            return
        self.steps += 1
        idx = self.rng.integers(self.memory.episodes, size=min(self.cfg.agem_batch_episodes, self.memory.episodes))
        loss = -self.log_likelihood(ctx.env, self.memory.take(idx), self.actor_params(ctx.task))
        ref = torch.autograd.grad(loss, ctx.params, allow_unused=True)
        g = torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1) for p in ctx.params])
        g_ref = torch.cat([(torch.zeros_like(p) if r is None else r).reshape(-1) for p, r in zip(ctx.params, ref)])
        dot, ref_sq = torch.dot(g, g_ref), torch.dot(g_ref, g_ref)
        if dot >= 0 or ref_sq == 0:
            return
        self.projected += 1
        g = g - (dot / ref_sq) * g_ref
        at = 0
        for p in ctx.params:
            n = p.numel()
            p.grad = g[at:at + n].view_as(p).clone()
            at += n

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        keep = buffer.sample(min(self.cfg.agem_memory_episodes, buffer.size), self.rng)
        self.memory = keep if self.memory is None else Batch.cat([self.memory, keep])
        return {"agem_memory_episodes": self.memory.episodes,
                "agem_projected": self.projected / self.steps if self.steps else 0.0}

    def state(self) -> dict[str, dict[str, np.ndarray]]:
        out = super().state()
        if self.memory is not None:
            out["weights"].update({f"agem.{f}": getattr(self.memory, f) for f in _FIELDS})
        return out

    def load_state(self, files: dict[str, dict[str, np.ndarray]], folder: str) -> None:
        super().load_state(files, folder)
        w = files["weights"]
        self.memory = Batch(*(np.array(w[f"agem.{f}"]) for f in _FIELDS)) if "agem.records" in w else None
