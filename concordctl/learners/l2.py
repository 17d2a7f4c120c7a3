"""L2: a quadratic penalty pulling the actor back to its weights after the previous teammate (a
baseline of MEAL, the continual multi-agent Overcooked benchmark)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from concordctl.learners.config import NONNEG, CoreConfig, setting
from concordctl.learners.core import EpisodeBuffer, Learner, StepContext, weighted_drift


@dataclass
class L2Config(CoreConfig):
    l2_lambda: float = setting(1.0, NONNEG)  # the penalty's weight (not tuned here: set it with --set)


class L2(Learner):
    """After each teammate the actor's weights ``theta*`` are kept; the next teammate's actor steps
    pay ``lambda / 2 * sum (theta - theta*)^2`` (every weight equally important: EWC without the
    Fisher information, and only the previous teammate's weights)."""

    algo = "l2"
    Config = L2Config
    after_task_name = "keeping the actor's weights"
    after_task_part = "l2_anchor"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.star: dict[str, torch.Tensor] = {}

    def extra_loss(self, ctx: StepContext) -> torch.Tensor | None:
        if not self.star:
            return None
        return 0.5 * self.cfg.l2_lambda * weighted_drift(self.actor.named_parameters(), self.star)

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        self.star = {n: p.detach().clone() for n, p in self.actor.named_parameters()}
        return {"l2_anchor_norm": float(torch.cat([s.reshape(-1) for s in self.star.values()]).norm())}

    def state(self) -> dict[str, dict[str, np.ndarray]]:
        out = super().state()
        out["weights"].update({f"l2.star.{n}": s.numpy().copy() for n, s in self.star.items()})
        return out

    def load_state(self, files: dict[str, dict[str, np.ndarray]], folder: str) -> None:
        super().load_state(files, folder)
        w = files["weights"]
        self.star = {k[len("l2.star."):]: torch.from_numpy(np.array(v)) for k, v in w.items() if k.startswith("l2.star.")}
