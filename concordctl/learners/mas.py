"""MAS, memory-aware synapses (Aljundi et al. 2018), on the actor: a weight's importance is how much
the actor's output moves with it, measured without rewards or labels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from concordctl.learners.config import NONNEG, CoreConfig, setting, size
from concordctl.learners.core import EpisodeBuffer, Learner, StepContext, masked_mean, weighted_drift
from concordctl.learners.nets import actor_sequence


@dataclass
class MASConfig(CoreConfig):
    mas_lambda: float = setting(1.0, NONNEG)  # the penalty's weight (not tuned here: set it with --set)
    mas_batches: int = setting(4, size(10_000))  # replayed batches the importance is estimated from


class MAS(Learner):
    """After each teammate, the importance ``Omega_task`` of every actor weight is the mean, over
    ``mas_batches`` batches of that teammate's episodes, of the absolute gradient of the squared L2
    norm of the actor's output (its logits, averaged over the steps the episodes ran); importances
    add up over teammates, ``Omega = Omega_old + Omega_task``, and later teammates pay
    ``lambda * sum Omega (theta - theta*)^2`` with ``theta*`` the weights after the last teammate.
    The paper averages per-sample gradients; here a batch's mean output norm gives one gradient
    (cheaper, and it keeps the same zero-label measure of sensitivity)."""

    algo = "mas"
    Config = MASConfig
    after_task_name = "the weights' importance"
    after_task_part = "mas_importance"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.omega: dict[str, torch.Tensor] = {}
        self.star: dict[str, torch.Tensor] = {}

    def extra_loss(self, ctx: StepContext) -> torch.Tensor | None:
        if not self.omega:
            return None
        return self.cfg.mas_lambda * weighted_drift(self.actor.named_parameters(), self.star, self.omega)

    def output_norm(self, env, b, task: int) -> torch.Tensor:
        """The mean over the steps ``b``'s episodes ran (and the AI agents) of ``||logits||_2^2``."""
        T, B = b.reward.shape[:2]
        obs, _ = env.decode(b.records, np.arange(T)[:, None])
        valid, _ = env.masks(b.records)
        x, cols = self.sequence_inputs(obs, torch.from_numpy(b.ai_actions), b.members)
        logits = actor_sequence(self.actor_params(task), x, cols=cols).view(T, B, self.n_ai, -1)
        return masked_mean((logits ** 2).sum(-1), None if valid is None else valid.unsqueeze(-1))

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        env = env_factory(self.cfg.batch_episodes)
        omega = {n: torch.zeros_like(p) for n, p in self.actor.named_parameters()}
        n_batches = self.cfg.mas_batches
        for i in range(n_batches):
            self._phase("MAS importance", i, n_batches)
            b = buffer.sample(min(self.cfg.batch_episodes, buffer.size), self.rng)
            norm = self.output_norm(env, b, task)
            self.actor.zero_grad()
            norm.backward()
            for n, p in self.actor.named_parameters():
                omega[n] += p.grad.detach().abs() / n_batches
        for n, p in self.actor.named_parameters():
            old = self.omega.get(n)
            self.omega[n] = omega[n] if old is None else old + omega[n]
            self.star[n] = p.detach().clone()
        self._phase("MAS importance", n_batches, n_batches)
        return {"mas_importance_mean": float(torch.cat([o.reshape(-1) for o in self.omega.values()]).mean())}

    def state(self) -> dict[str, dict[str, np.ndarray]]:
        out = super().state()
        for n in self.omega:
            out["weights"][f"mas.omega.{n}"] = self.omega[n].numpy().copy()
            out["weights"][f"mas.star.{n}"] = self.star[n].numpy().copy()
        return out

    def load_state(self, files: dict[str, dict[str, np.ndarray]], folder: str) -> None:
        super().load_state(files, folder)
        w = files["weights"]
        self.omega = {k[len("mas.omega."):]: torch.from_numpy(np.array(v)) for k, v in w.items()
                      if k.startswith("mas.omega.")}
        self.star = {k[len("mas.star."):]: torch.from_numpy(np.array(v)) for k, v in w.items()
                     if k.startswith("mas.star.")}
