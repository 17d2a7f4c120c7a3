"""The AI seat of a browser game: a zoo policy, or a trained run's checkpoint.

Both act on the live engine env of one game (``OvercookedVecEnv`` with one env), one step at a time.

* :class:`ZooAgent`: a zoo policy reads its own encoding of its chef's view and samples from its
  softmax, as in ``teammates.play.Team.act``.
* :class:`RunAgent`: the actor of a run's checkpoint, as ``eval matrix`` plays it. Vanilla, EWC and
  CLEAR use their one actor; Oracle gets what it gets for a teammate outside its stream (the mean
  one-hot, or its per-teammate actors in turn by game); Concord (and Concord (ID), which cannot be
  told a person's identity) recognises its partner from the first games with that person: the
  first game is played with the actor of the mean of the embeddings learned so far, and every later
  game with the actor generated from the mean of the recogniser's last-step predictions over the
  earlier games with the same participant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from concordctl.errors import ConcordError

__all__ = ["ZooAgent", "RunAgent", "Partner", "load_zoo_partner", "load_run_partner"]


class ZooAgent:
    """A zoo policy acting for ``seat``."""

    def __init__(self, record, seat: int, seed: int = 0):
        self.net = record.network()
        self.encoding = record.encoding
        self.seat = seat
        self.gen = torch.Generator().manual_seed(int(seed))

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act(self, env) -> int:
        obs = env.encode(self.encoding)[:, self.seat]
        logits = self.net(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)))
        return int(torch.multinomial(torch.softmax(logits, -1), 1, generator=self.gen)[0, 0])

    def observe(self, human_action: int) -> None:
        pass

    def finish(self) -> dict:
        return {}


class Partner:
    """What the lobby offers: a label and how to make an agent for one game (None: a person)."""

    def __init__(self, pid: str, label: str, kind: str, make=None, layout: str | None = None):
        self.id, self.label, self.kind, self.make, self.layout = pid, label, kind, make, layout

    def describe(self) -> dict:
        return {"id": self.id, "label": self.label, "kind": self.kind}


def load_zoo_partner(zoo_path: Path, entry_id: str, layout: str) -> Partner:
    from concordctl.teammates.store import Zoo

    with Zoo(zoo_path) as zoo:
        rec = zoo.policy(entry_id)
    if rec.layout != layout:
        raise ConcordError(f"{zoo_path}: --partner {entry_id!r} plays {rec.layout!r}, the game is on {layout!r}")
    return Partner(f"zoo:{entry_id}", f"{entry_id} ({rec.kind})", "zoo",
                   lambda seat, seed, participant, memory: ZooAgent(rec, seat, seed), rec.layout)


class _RunModel:
    """A run folder's learner, loaded once and shared by every game with it (acting has no state
    in the learner: each game keeps its own hidden state and previous action)."""

    def __init__(self, run_dir: Path, checkpoint: int | None, horizon: int):
        from concordctl.runs.run import build_learner, env_info, finished_tasks, load_checkpoint, read_json
        from concordctl.learners.teamenv import OvercookedTeamEnv
        from concordctl.streams import from_dict
        from concordctl.teammates.play import Team
        from concordctl.zoo.families import get_family

        self.run_dir = Path(run_dir)
        if not (self.run_dir / "config.json").is_file():
            raise ConcordError(f"{self.run_dir}: not a run folder (no config.json); --run takes a folder written by "
                               "`concordctl train`")
        config = read_json(self.run_dir / "config.json")
        spec = from_dict(config["stream"])
        if not get_family(spec.env.family).browser_game:
            raise ConcordError(f"{self.run_dir}: the run plays {spec.env.family!r}; the browser game is Overcooked")
        done = finished_tasks(self.run_dir)
        t = int(checkpoint) if checkpoint is not None else done
        if t < 1 or t > done:
            raise ConcordError(f"{self.run_dir}: checkpoint {t} is not finished (finished: 1..{done})")
        self.layout, self.spec, self.task = spec.env.layout, spec, t
        # a view of the engine only for decoding records and sizes (its horizon: the game's)
        self.view = OvercookedTeamEnv(spec.env.layout, 1, horizon, Team([], []), ai_seat=0)
        learner = build_learner(config, env_info(self.view))
        load_checkpoint(self.run_dir, t, learner)
        learner.task = t - 1
        self.learner = learner
        self.algo = str(config["algo"])
        self.label = str(config.get("label", config["algo"]))
        self.epsilon = float(spec.eval.epsilon)


class RunAgent:
    """A run's checkpoint acting for ``seat`` in one game; ``memory`` holds the recogniser's
    predictions from this participant's earlier games with the same run (Concord)."""

    def __init__(self, model: _RunModel, seat: int, seed: int, memory: list | None, game_index: int = 0):
        from concordctl.learners.concord import Concord
        from concordctl.learners.oracle import Oracle

        self.m, self.seat = model, seat
        lr = model.learner
        self.gen = torch.Generator().manual_seed(int(seed))
        self.memory = memory if memory is not None else []
        self.extra = None
        self.concord = isinstance(lr, Concord)
        if self.concord:
            z = torch.stack(self.memory).mean(0) if self.memory else lr.embeddings[:model.task].mean(0)
            self.params = {k: v.detach() for k, v in lr.params_for(z.detach()).items()}
        elif isinstance(lr, Oracle):
            if lr.per_teammate:  # a person is outside the stream: its teammates' actors in turn, by game
                self.params = lr.actor_params(game_index % lr.n_tasks)
            else:  # the shared actor with the mean one-hot
                self.params, self.extra = lr.actor_params(lr.task), lr.test_inputs(np.array([lr.n_tasks]))[1]
        else:
            self.params = lr.actor_params(lr.task)
        self.params = {k: v.detach() for k, v in self.params.items()}
        self.h = torch.zeros(1, lr.cfg.actor_hidden)
        self.prev = torch.full((1, 1), -1, dtype=torch.long)
        self.records: list[np.ndarray] = []
        self.partner_actions: list[int] = []

    @torch.no_grad()
    def act(self, env) -> int:
        from concordctl.learners.core import mixed_probs
        from concordctl.learners.nets import actor_step

        lr = self.m.learner
        codes = env.codes()  # [1, 2 views, N]
        self._codes = codes
        obs = env.decode(codes[:, self.seat], env.timestep)  # [1, W, H, C]
        x = torch.from_numpy(obs.reshape(1, 1, -1)).float()
        logits, self.h = actor_step(self.params, lr.actor_inputs(x, self.prev, self.extra), self.h)
        a = torch.multinomial(mixed_probs(logits, self.m.epsilon, None), 1, generator=self.gen).squeeze(-1)
        self.prev = a.view(1, 1)
        return int(a[0])

    def observe(self, partner_action: int) -> None:
        """The partner's action of the step just taken (the recogniser reads them)."""
        if self.concord:
            rec = self._codes[:, [self.seat, 1 - self.seat]]  # AI's view first, as the learners record it
            self.records.append(rec.astype(self.m.view.code_dtype))
            self.partner_actions.append(int(partner_action))

    def finish(self) -> dict:
        """End of the game: Concord adds its prediction of who the partner is to the memory."""
        if not self.concord or not self.records:
            return {}
        records = np.stack(self.records)  # [T, 1, 2, N]
        tm = np.asarray(self.partner_actions, dtype=np.int64).reshape(-1, 1, 1)
        view = self.m.view
        if view.horizon < records.shape[0]:
            view = type(view)(self.m.layout, 1, records.shape[0], view.team, ai_seat=0)
        pred = self.m.learner.recognise(view, records, tm)[0].detach()
        self.memory.append(pred)
        return {"recognised_from_games": len(self.memory) - 1, "prediction": pred.tolist()}


def load_run_partner(run_dir: Path, layout: str, horizon: int, checkpoint: int | None = None) -> Partner:
    model = _RunModel(run_dir, checkpoint, horizon)
    if model.layout != layout:
        raise ConcordError(f"{run_dir}: the run plays {model.layout!r}, the game is on {layout!r} (--layout)")

    def make(seat: int, seed: int, participant: str, memory: dict[str, Any]) -> RunAgent:
        key = (participant, str(model.run_dir))
        games = memory.setdefault(key, {"preds": [], "games": 0})
        agent = RunAgent(model, seat, seed, games["preds"], games["games"])
        games["games"] += 1
        return agent

    name = model.run_dir.name
    return Partner(f"run:{name}", f"{model.label} ({name}, after teammate {model.task})", "run", make, model.layout)
