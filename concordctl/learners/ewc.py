"""Online EWC (Schwarz et al. 2018) on the actor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from concordctl.learners.config import NONNEG, UNIT, CoreConfig, setting, size
from concordctl.learners.core import EpisodeBuffer, Learner, StepContext, weighted_drift


@dataclass
class EWCConfig(CoreConfig):
    ewc_lambda: float = setting(1000.0, NONNEG)  # the penalty's weight
    ewc_gamma: float = setting(0.99, UNIT)  # decay of the earlier teammates' Fisher information
    ewc_batches: int = setting(4, size(10_000))  # replayed batches the Fisher information is estimated from


class OnlineEWC(Learner):
    """Online EWC on the actor: after each teammate, ``F = gamma F_old + F_task`` with ``F_task``
    the mean squared gradient of the policy's log-likelihood of its actions over replayed batches;
    later teammates pay ``lambda / 2 * sum F (theta - theta*)^2``."""

    algo = "ewc"
    Config = EWCConfig
    after_task_name = "the Fisher information"
    after_task_part = "ewc_fisher"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.fisher: dict[str, torch.Tensor] = {}
        self.star: dict[str, torch.Tensor] = {}

    def extra_loss(self, ctx: StepContext) -> torch.Tensor | None:
        if not self.fisher:
            return None
        return 0.5 * self.cfg.ewc_lambda * weighted_drift(self.actor.named_parameters(), self.star, self.fisher)

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        env = env_factory(self.cfg.batch_episodes)
        fisher = {n: torch.zeros_like(p) for n, p in self.actor.named_parameters()}
        n_batches = self.cfg.ewc_batches
        for i in range(n_batches):
            self._phase("EWC Fisher information", i, n_batches)
            b = buffer.sample(min(self.cfg.batch_episodes, buffer.size), self.rng)
            ll = self.log_likelihood(env, b, self.actor_params(task))
            self.actor.zero_grad()
            ll.backward()
            for n, p in self.actor.named_parameters():
                fisher[n] += p.grad.detach() ** 2 / n_batches
        for n, p in self.actor.named_parameters():
            old = self.fisher.get(n)
            self.fisher[n] = fisher[n] if old is None else self.cfg.ewc_gamma * old + fisher[n]
            self.star[n] = p.detach().clone()
        self._phase("EWC Fisher information", n_batches, n_batches)
        return {"ewc_fisher_mean": float(torch.cat([f.reshape(-1) for f in self.fisher.values()]).mean())}

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        for n in self.fisher:
            out[f"ewc.fisher.{n}"] = self.fisher[n].numpy().copy()
            out[f"ewc.star.{n}"] = self.star[n].numpy().copy()
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray], where: str) -> None:
        super().load_arrays(arrays, where)
        self.fisher = {k[len("ewc.fisher."):]: torch.from_numpy(np.array(v)) for k, v in arrays.items()
                       if k.startswith("ewc.fisher.")}
        self.star = {k[len("ewc.star."):]: torch.from_numpy(np.array(v)) for k, v in arrays.items()
                     if k.startswith("ewc.star.")}
