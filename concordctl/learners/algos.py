"""The continual strategies on top of the DOP core: Vanilla, online EWC, CLEAR, Oracle, Concord
and Concord (ID).  Each overrides a few hooks of :class:`concordctl.learners.core.Learner`."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from concordctl.compact import compact
from concordctl.learners.core import Batch, EpisodeBuffer, Learner
from concordctl.learners.nets import (Actor, ActorParams, DecomposedCritic, HyperActor, Recogniser, TaskCritics,
                                     init_actor_params)


class Vanilla(Learner):
    """DOP trained on the teammates one after another, nothing against forgetting."""

    algo = "vanilla"


class OnlineEWC(Learner):
    """Online EWC on the actor: after each teammate, ``F = gamma F_old + F_task`` with ``F_task``
    the mean squared gradient of the policy's log-likelihood of its actions over replayed batches;
    later teammates pay ``lambda / 2 * sum F (theta - theta*)^2``."""

    algo = "ewc"
    after_task_name = "the Fisher information"
    after_task_part = "ewc_fisher"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.fisher: dict[str, torch.Tensor] = {}
        self.star: dict[str, torch.Tensor] = {}

    def extra_actor_loss(self, batch_stats: dict) -> torch.Tensor | None:
        if not self.fisher:
            return None
        loss = torch.zeros(())
        for name, p in self.actor.named_parameters():
            loss = loss + (self.fisher[name] * (p - self.star[name]) ** 2).sum()
        return 0.5 * self.cfg.ewc_lambda * loss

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


class Clear(Learner):
    """CLEAR: keeps a few episodes of every earlier teammate; the critic's replayed batches are half
    new, half old (the critic learns the old teammates' values from them with tree-backup), and on old
    episodes the actor is cloned towards the actions it took then (cross-entropy, as the paper does;
    like the paper, no constraint is put on the critic)."""

    algo = "clear"
    after_task_name = "keeping replay episodes"
    after_task_part = "clear_replay"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.replay: Batch | None = None

    def replay_batch(self, n: int) -> Batch | None:
        if self.replay is None or n <= 0:
            return None
        return self.replay.take(self.rng.integers(self.replay.episodes, size=n))

    def extra_actor_loss(self, batch_stats: dict) -> torch.Tensor | None:
        if self.replay is None:
            return None
        env = batch_stats["env"]
        # spread over the batch's actor steps: batch x fraction old episodes per batch in all
        cfg = self.cfg
        n = max(1, int(round(cfg.batch_episodes * cfg.clear_replay_fraction / cfg.actor_minibatches)))
        idx = self.rng.integers(self.replay.episodes, size=n)
        clone = -self.log_likelihood(env, self.replay.take(idx), self.actor_params(self.task))
        return self.cfg.clear_clone_weight * clone

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        keep = buffer.sample(min(self.cfg.clear_replay_episodes, buffer.size), self.rng)
        self.replay = keep if self.replay is None else Batch.cat([self.replay, keep])
        return {"clear_replay_episodes": self.replay.episodes}

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        if self.replay is not None:
            for f in ("records", "ai_actions", "tm_actions", "reward", "sparse", "members"):
                out[f"clear.{f}"] = getattr(self.replay, f)
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray], where: str) -> None:
        super().load_arrays(arrays, where)
        if "clear.records" in arrays:
            self.replay = Batch(*(np.array(arrays[f"clear.{f}"]) for f in
                                  ("records", "ai_actions", "tm_actions", "reward", "sparse", "members")))


class Oracle(Learner):
    """Multi-task DOP: every batch plays all teammates at once, and the agent is told the teammate in
    training and at test. With ``oracle_actor: shared`` one actor reads the teammate as a one-hot
    input; with ``heads`` the teammates share the fc and GRU layers and each has an output layer;
    with ``per_teammate`` each has an actor of its own. ``oracle_critic: per_teammate`` gives each
    teammate a critic of its own; with a shared critic, ``critic_task_input`` tells it the teammate.
    All of them learn together from the same shuffled batches."""

    algo = "oracle"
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


class Concord(Learner):
    """Concord: a hyper-network generates the actor from a learned embedding of the teammate; a
    regulariser keeps the actors it generates for earlier teammates; a recogniser, trained after
    each teammate on a small buffer of every teammate met so far, recognises the teammate at test
    from a few episodes."""

    algo = "concord"
    after_task_name = "the recogniser"
    after_task_part = "recogniser"

    def build_actor(self) -> None:
        cfg = self.cfg
        self.hyper = HyperActor(self.actor_in, cfg.actor_hidden, self.n_actions, cfg.emb_dim, cfg.hyper_hidden, self.gen)
        self.embeddings = torch.nn.Parameter(torch.randn(self.n_tasks, cfg.emb_dim, generator=self.gen))
        self.recogniser = Recogniser(self.n_tm * (self.obs_dim + self.n_actions), cfg.recogniser_hidden, cfg.emb_dim,
                                     cfg.recogniser_dropout)
        self.reg_targets: torch.Tensor | None = None  # generated parameters of earlier teammates' actors
        self.rec_buffer: dict[str, np.ndarray] = {}
        self.recogniser_trained = False

    def actor_modules(self) -> list[torch.nn.Module]:
        return [self.hyper]

    def modules(self) -> dict[str, torch.nn.Module]:
        holder = torch.nn.Module()
        holder.register_parameter("z", self.embeddings)
        return {"hyper": self.hyper, "embeddings": holder, "recogniser": self.recogniser, "critic": self.critic}

    def make_actor_optimizer(self) -> torch.optim.Optimizer:
        lr_z = self.cfg.lr_embedding or self.cfg.lr_hyper
        return torch.optim.Adam([{"params": list(self.hyper.parameters())}, {"params": [self.embeddings], "lr": lr_z}],
                                lr=self.cfg.lr_hyper)

    def make_extra_optimizer(self) -> torch.optim.Optimizer | None:
        # reg_step separate: the regulariser has its own Adam, so its gradients, large next to a
        # new teammate's actor gradients, do not fill the actor's Adam statistics
        if self.cfg.reg_step != "separate":
            return None
        return torch.optim.Adam(self.hyper.parameters(), lr=self.cfg.lr_hyper)

    def actor_params(self, task: int | None = None) -> ActorParams:
        t = self.task if task is None else task
        return self.hyper.params(self.embeddings[t])

    def params_for(self, z: torch.Tensor) -> ActorParams:
        return self.hyper.params(z)

    def before_task(self, task: int) -> None:
        super().before_task(task)
        with torch.no_grad():
            self.reg_targets = self.hyper.flat(self.embeddings[:task]).clone() if task > 0 else None
            if task > 0 and self.cfg.embedding_init == "previous":
                # the new teammate's actor starts as the last one (plus a little noise to tell them apart)
                noise = torch.randn(self.cfg.emb_dim, generator=self.gen) * self.cfg.embedding_init_noise
                self.embeddings[task] = self.embeddings[task - 1] + noise

    def extra_actor_loss(self, batch_stats: dict) -> torch.Tensor | None:
        # only the current teammate's embedding gets gradients (from the actor loss); earlier ones are
        # fixed, as the recogniser's targets
        if self.reg_targets is None or self.cfg.beta_reg == 0:
            return None
        # the sum over earlier teammates, estimated without bias from a few of them per step (each
        # generated actor is ~70k numbers; all twelve of a long stream at every step would dominate)
        t = self.task
        m = min(t, self.cfg.reg_sample)
        idx = torch.from_numpy(np.sort(self.rng.choice(t, size=m, replace=False))) if m < t else torch.arange(t)
        gen = self.hyper.flat(self.embeddings[idx].detach())
        return self.cfg.beta_reg * (t / m) * ((gen - self.reg_targets[idx]) ** 2).sum(-1).sum()

    # ------------------------------------------------------------------ recogniser
    def recogniser_inputs(self, env, records: np.ndarray, tm_actions: np.ndarray,
                          timestep: np.ndarray | int | None = None) -> torch.Tensor:
        """Inputs ``[..., n_tm * (D + A)]``: every teammate's observation and action, from records
        ``[T, E, ...]`` and actions ``[T, E, n_tm]`` (or one step's, with its ``timestep``)."""
        if timestep is None:
            timestep = np.arange(records.shape[0])[:, None]
        obs, _ = env.decode(records, timestep, who="teammates")  # [..., n_tm, D]
        a = F.one_hot(torch.from_numpy(np.asarray(tm_actions).astype(np.int64)), self.n_actions).float()
        x = torch.cat([obs, a], -1)
        return x.reshape(*x.shape[:-2], -1)

    @staticmethod
    def _last_valid(valid: torch.Tensor | None, T: int, E: int) -> torch.Tensor:
        """Index of every episode's last step ``[E]`` (all T steps without masks)."""
        if valid is None:
            return torch.full((E,), T - 1, dtype=torch.long)
        return (valid.sum(0).long() - 1).clamp_min(0)

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        cfg = self.cfg
        n = cfg.recogniser_train_episodes + cfg.recogniser_val_episodes
        env = env_factory(n)
        self._phase("recogniser: playing its episodes", 0, 1)
        batch, _ = self.rollout(env, np.full(n, task), eps=self.probe_epsilon(0.0),
                                params={k: v.detach() for k, v in self.actor_params(task).items()})
        self.rec_buffer[f"records.{task}"] = batch.records
        self.rec_buffer[f"tm_actions.{task}"] = batch.tm_actions.astype(np.int8)
        self._phase("recogniser: playing its episodes", 1, 1)
        return self.train_recogniser(env, task)

    def train_recogniser(self, env, task: int) -> dict:
        cfg = self.cfg
        ntr = cfg.recogniser_train_episodes
        opt = torch.optim.Adam(self.recogniser.parameters(), lr=cfg.recogniser_lr)
        z = self.embeddings.detach()
        recs = [self.rec_buffer[f"records.{i}"] for i in range(task + 1)]
        inputs = [self.recogniser_inputs(env, r, self.rec_buffer[f"tm_actions.{i}"]) for i, r in enumerate(recs)]
        T = inputs[0].shape[0]
        # weights lambda^(L-1-t) over each episode's L steps, normalised per episode
        last = torch.cat([self._last_valid(env.masks(r)[0], T, r.shape[1]) for r in recs])  # [E]
        t = torch.arange(T, dtype=torch.float32)[:, None]
        w_all = torch.where(t <= last[None].float(), cfg.recogniser_lambda ** (last[None].float() - t),
                            torch.zeros(()))
        w_all = w_all / w_all.sum(0, keepdim=True)
        sizes = [x.shape[1] for x in inputs]
        starts = np.cumsum([0] + sizes[:-1])
        tr_idx = torch.from_numpy(np.concatenate([s + np.arange(ntr) for s in starts]))
        va_idx = torch.from_numpy(np.concatenate([s + np.arange(ntr, n) for s, n in zip(starts, sizes)]).astype(np.int64))
        x_all, cols = compact(torch.cat(inputs, 1))  # the input features these episodes use, once for every epoch
        x_tr, x_va = x_all[:, tr_idx], x_all[:, va_idx]
        w_tr, w_va = w_all[:, tr_idx], w_all[:, va_idx]
        z_tr = torch.cat([z[i].expand(ntr, -1) for i in range(task + 1)])
        z_va = torch.cat([z[i].expand(x.shape[1] - ntr, -1) for i, x in enumerate(inputs)])

        def loss_of(x, zz, w):
            pred = self.recogniser(x, cols)
            return (w * ((pred - zz.unsqueeze(0)) ** 2).sum(-1)).sum(0).mean()

        # each epoch's training episodes: all of them, or (beyond recogniser_batch_episodes) as many of
        # every teammate drawn afresh, so an epoch costs the same however many teammates were met
        cap, k = cfg.recogniser_batch_episodes, ntr
        if cap and (task + 1) * ntr > cap:
            k = max(1, cap // (task + 1))
        draw = torch.Generator().manual_seed(self.seed * 1000 + task + 77)
        best, best_state, since_best, epochs = float("inf"), None, 0, 0
        for epoch in range(cfg.recogniser_epochs):
            self._phase("recogniser: training", epoch, cfg.recogniser_epochs)
            self.recogniser.train()
            if k < ntr:
                pick = torch.cat([i * ntr + torch.randperm(ntr, generator=draw)[:k] for i in range(task + 1)])
                loss = loss_of(x_tr[:, pick], z_tr[pick], w_tr[:, pick])
            else:
                loss = loss_of(x_tr, z_tr, w_tr)
            opt.zero_grad()
            loss.backward()
            opt.step()
            epochs = epoch + 1
            self.recogniser.eval()
            with torch.no_grad():
                val = float(loss_of(x_va, z_va, w_va)) if x_va.shape[1] else float(loss)
            if val < best:
                best, best_state, since_best = val, {k_: v.clone() for k_, v in self.recogniser.state_dict().items()}, 0
            else:
                since_best += 1
                if cfg.recogniser_patience and since_best >= cfg.recogniser_patience:
                    break  # the validation loss has stopped improving
        self._phase("recogniser: training", cfg.recogniser_epochs, cfg.recogniser_epochs)
        if best_state is not None:
            self.recogniser.load_state_dict(best_state)
        self.recogniser.eval()
        self.recogniser_trained = True
        return {"recogniser_train_loss": loss.item(), "recogniser_val_loss": best, "recogniser_epochs": epochs,
                "recogniser_episodes_per_epoch": k * (task + 1)}

    def probe_epsilon(self, eps: float) -> float:
        """The share of random actions in the episodes the recogniser reads: ``eps`` with the actor
        probe, 1 (uniformly random actions) with ``recognition_probe: random``."""
        return 1.0 if self.cfg.recognition_probe == "random" else eps

    @torch.no_grad()
    def recognise(self, env, records: np.ndarray, tm_actions: np.ndarray) -> torch.Tensor:
        """The recogniser's prediction at each episode's last step ``[E, emb]``."""
        self.recogniser.eval()
        pred = self.recogniser(*compact(self.recogniser_inputs(env, records, tm_actions)))  # [T, E, emb]
        last = self._last_valid(env.masks(records)[0], pred.shape[0], pred.shape[1])
        return pred[last, torch.arange(pred.shape[1])]

    def recogniser_buffer(self) -> dict[str, np.ndarray]:
        out = dict(self.rec_buffer)
        out["embeddings"] = self.embeddings.detach().numpy().copy()
        return out

    def load_recogniser_buffer(self, arrays: dict[str, np.ndarray]) -> None:
        self.rec_buffer = {k: np.array(v) for k, v in arrays.items() if k != "embeddings"}
        self.recogniser_trained = bool(self.rec_buffer)


class ConcordID(Concord):
    """Concord told the teammate at test: the learned embedding instead of the recognised one."""

    algo = "concord-id"
    told_identity = True


LEARNERS: dict[str, type[Learner]] = {cls.algo: cls for cls in (Vanilla, OnlineEWC, Clear, Oracle, Concord, ConcordID)}
