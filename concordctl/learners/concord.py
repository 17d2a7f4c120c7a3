"""Concord: a hyper-network actor generated from a teammate embedding, a regulariser that keeps the
earlier teammates' actors, and a recogniser that tells the teammate from a few episodes at test."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from concordctl.compact import compact
from concordctl.learners.config import NONNEG, RATE, UNIT, CoreConfig, setting, size
from concordctl.learners.core import EpisodeBuffer, Learner, Probe, StepContext, TestPolicy, mixed_probs, runs_of
from concordctl.learners.nets import ActorParams, HyperActor, Recogniser, actor_step


@dataclass
class ConcordConfig(CoreConfig):
    emb_dim: int = setting(32, size(1024))
    hyper_hidden: int = setting(20, size(4096))
    lr_hyper: float = setting(1e-3, RATE)  # Adam, hyper-network and embeddings
    lr_embedding: float = setting(0.0, UNIT, below="0 (the hyper-network's rate) or positive")  # the embeddings'
    # own Adam rate; 0: lr_hyper (the paper: one rate for both)
    beta_reg: float = setting(2.0, NONNEG)
    embedding_init: str = setting("random", choices=("random", "previous"))  # a new teammate's embedding: random
    # (N(0, 1)) or previous (the last one's,
    embedding_init_noise: float = setting(0.5, NONNEG)  # plus this much noise), so that its actor starts as the
    # last one
    hyper_step: str = setting("adam", choices=("adam", "actor"))  # adam: one Adam over the hyper-network (the
    # paper); actor: its output layers take the step that moves the current teammate's generated actor as a
    # plain actor's RMSprop at lr_actor would (the hidden layers and embeddings keep Adam; the regulariser
    # then takes its own step, as with reg_step separate; docs/learners.md)
    reg_sample: int = setting(4, size(10_000))  # earlier teammates in each step's estimate of the regulariser's sum
    reg_step: str = setting("joint", choices=("joint", "separate"))  # joint: one Adam step on actor loss +
    # regulariser (the paper); separate: the actor loss's Adam step, then the regulariser's own Adam step
    # (docs/learners.md)
    recognition_probe: str = setting("actor", choices=("actor", "random"))  # how the agent plays the episodes
    # the recogniser reads, in its buffer and at test: actor (its own actor in the buffer, the mean embedding's
    # at test) or random (uniform random actions in both, so test episodes look like the training ones;
    # docs/learners.md)
    recognition_output: str = setting("embedding", choices=("embedding", "nearest"))  # the actor at test:
    # generated from the recognised embedding (the paper) or from the learned embedding nearest to it, so a
    # prediction between two teammates plays one of their actors, not a blend of both (docs/learners.md)
    recogniser_hidden: int = setting(64, size(4096))
    recogniser_dropout: float = setting(0.3, (0.0, 1.0, True, False))
    recogniser_lambda: float = setting(0.994, UNIT)
    recogniser_lr: float = setting(1e-3, RATE)
    recogniser_train_episodes: int = setting(32, size(100_000))
    recogniser_val_episodes: int = setting(4, (0, 100_000, True, True))
    recogniser_epochs: int = setting(100, size(100_000))  # at most this many Adam steps, one per epoch
    recogniser_batch_episodes: int = setting(64, (0, 100_000, True, True))  # an epoch's training episodes: all
    # while they are at most this many, else this many drawn afresh each epoch, as many of every teammate (so its
    # cost stays flat as teammates add up)
    recogniser_patience: int = setting(20, (0, 100_000, True, True))  # stop after this many epochs without a
    # better validation loss (0: never)
    recogniser_reset: bool = False  # train a freshly initialised recogniser after every teammate (on the buffer of
    # every teammate so far, as always), not the last teammate's one further (docs/learners.md, "The recogniser")


class Concord(Learner):
    """Concord: a hyper-network generates the actor from a learned embedding of the teammate; a
    regulariser keeps the actors it generates for earlier teammates; a recogniser, trained after
    each teammate on a small buffer of every teammate met so far, recognises the teammate at test
    from a few episodes."""

    algo = "concord"
    Config = ConcordConfig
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

    def make_actor_optimizer(self) -> torch.optim.Optimizer | "GeneratedStep":
        cfg = self.cfg
        lr_z = cfg.lr_embedding or cfg.lr_hyper
        if cfg.hyper_step == "actor":
            return GeneratedStep(self.hyper, self.embeddings, lambda: self.task, cfg.lr_hyper, lr_z, cfg.lr_actor,
                                 cfg.rms_alpha, cfg.rms_eps)
        return torch.optim.Adam([{"params": list(self.hyper.parameters())}, {"params": [self.embeddings], "lr": lr_z}],
                                lr=cfg.lr_hyper, fused=True)

    def make_extra_optimizer(self) -> torch.optim.Optimizer | None:
        # reg_step separate: the regulariser has its own Adam, so its gradients, large next to a
        # new teammate's actor gradients, do not fill the actor's Adam statistics (hyper_step actor
        # needs it too: its step reads the current teammate's gradient alone)
        if self.cfg.reg_step != "separate" and self.cfg.hyper_step != "actor":
            return None
        return torch.optim.Adam(self.hyper.parameters(), lr=self.cfg.lr_hyper, fused=True)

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

    def extra_loss(self, ctx: StepContext) -> torch.Tensor | None:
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
        if cfg.recogniser_reset:  # a fresh initialisation, drawn from (seed, teammate) without moving torch's generator
            with torch.random.fork_rng():
                torch.manual_seed(self.seed * 1000 + task + 333)
                for m in self.recogniser.modules():
                    if m is not self.recogniser and hasattr(m, "reset_parameters"):
                        m.reset_parameters()
        opt = torch.optim.Adam(self.recogniser.parameters(), lr=cfg.recogniser_lr, fused=True)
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

    # ------------------------------------------------------------------ checkpoint
    state_files = ("weights", "recogniser")

    def state(self) -> dict[str, dict[str, np.ndarray]]:
        """The weights, and the recogniser's buffer (every teammate's episodes so far, and the
        embeddings it is trained towards), which the next teammate's recogniser is trained on."""
        buffer = dict(self.rec_buffer)
        buffer["embeddings"] = self.embeddings.detach().numpy().copy()
        return {**super().state(), "recogniser": buffer}

    def load_state(self, files: dict[str, dict[str, np.ndarray]], folder: str) -> None:
        super().load_state(files, folder)
        self.rec_buffer = {k: np.array(v) for k, v in files["recogniser"].items() if k != "embeddings"}
        self.recogniser_trained = bool(self.rec_buffer)

    # ------------------------------------------------------------------ test time
    def test_probe(self, eps: float) -> tuple[ActorParams, float]:
        """Recognition episodes first, played by the actor of the mean of the embeddings learned so
        far (or at random, with ``recognition_probe: random``)."""
        return self.params_for(self.embeddings[:self.task + 1].mean(0)), self.probe_epsilon(eps)

    def test_policy(self, members: np.ndarray, players: Sequence[str], probe: Probe | None = None) -> TestPolicy:
        """Each player's actors generated from the recogniser's last-step predictions, averaged over
        each draw's recognition episodes, a draw for each equal share of the player's test envs
        (Concord (ID): a stream teammate's learned embedding instead); the predictions and the
        learned embeddings go to ``eval/embeddings.json``."""
        if probe is None:
            raise ValueError("Concord's test policy needs its recognition episodes (see test_probe)")
        R, D, N = probe.episodes, probe.draws, self.n_tasks
        preds = self.recognise(probe.env, probe.records, probe.tm_actions)
        dim = preds.shape[-1]
        z_hat = preds.view(-1, D, R, dim).mean(2)  # [players, draws, dim]
        if self.cfg.recognition_output == "nearest":  # the learned embedding nearest to each prediction
            known = self.embeddings[:self.task + 1].detach()
            z_hat = known[torch.cdist(z_hat.reshape(-1, dim), known).argmin(-1)].view(z_hat.shape)
        if self.told_identity:
            z_hat[:N] = self.embeddings[:N].detach().unsqueeze(1)
        params = self.params_for(z_hat.reshape(-1, dim))
        groups = []
        for i, a, b in runs_of(members):  # draw d plays the d-th share of the player's envs
            for d, part in enumerate(np.array_split(np.arange(a, b), D)):
                if part.size:
                    groups.append(({k: v[i * D + d] for k, v in params.items()}, int(part[0]), int(part[-1]) + 1))
        record = {"teammates": list(players), "learned": self.embeddings[:N].detach().tolist(),
                  "predicted": [{"teammate": int(p // (R * D)), "checkpoint": self.task + 1, "draw": int(p // R % D),
                                 "episode": int(p % R), "z": preds[p].tolist()} for p in range(preds.shape[0])]}
        return TestPolicy(groups, records={"embeddings": record})

    adapts_in_episode = True

    @torch.no_grad()
    def test_rollout(self, env, members: np.ndarray, eps: float) -> dict:
        """Zero-shot: within the test episode, after every step the recogniser's running prediction
        (from the mean embedding at the first step) generates the actor of the next action."""
        B, T, n = env.num_envs, env.horizon, self.n_ai
        env.reset(members)
        rec = self.recogniser
        rec.eval()
        z = self.embeddings[:self.task + 1].mean(0).expand(B, -1)
        h = torch.zeros(B * n, self.cfg.actor_hidden)
        hr = torch.zeros(1, B, rec.gru.hidden_size)
        prev = torch.full((B, n), -1, dtype=torch.long)
        info = {}
        for step in range(T):
            record = env.record()
            obs, _ = env.decode(record, step)
            params = self.params_for(z)
            if n > 1:
                params = {k: v.repeat_interleave(n, 0) for k, v in params.items()}
            logits, h = actor_step(params, self.actor_inputs(obs[:, :n], prev, None), h)
            avail = env.masks(record)[1]
            probs = mixed_probs(logits, eps, None if avail is None else avail.reshape(B * n, -1))
            a = torch.multinomial(probs, 1, generator=self.gen).squeeze(-1)
            tm, _, _, done, info = env.step(a.view(B, n).numpy())
            x = self.recogniser_inputs(env, record, tm, timestep=step)
            y, hr = rec.gru(torch.relu(rec.fc(x)).unsqueeze(0), hr)
            z = rec.out(y[0])
            prev = a.view(B, n)
            if done.all():
                break
        return info.get("episode", {})


class GeneratedStep:
    """The hyper-network's step with ``hyper_step: actor``: its hidden layers and the embeddings take
    Adam steps (at ``lr_hidden`` and ``lr_z``), and each output layer, ``w = W h + b`` with ``h`` the
    current teammate's hidden features, takes the step that moves the generated weights ``w`` by the
    step a plain actor's RMSprop (``lr_out``, ``alpha``, ``eps``) takes with their gradient ``g``:
    ``d = -lr g / (sqrt(v) + eps)``, ``W += d h^T / (1 + h.h)``, ``b += d / (1 + h.h)`` (the
    smallest change of ``(W, b)`` that moves ``w`` by ``d``).

    The actor loss reads only the current teammate's generated weights, so ``b``'s gradient is
    ``g`` and ``W``'s is ``g h^T``.  Rates sit in ``param_groups`` (Adam's two, then the output
    layers'), so annealing treats them like any optimiser's."""

    def __init__(self, hyper: HyperActor, embeddings: torch.Tensor, task, lr_hidden: float, lr_z: float,
                 lr_out: float, alpha: float, eps: float):
        self.hyper, self.embeddings, self.task = hyper, embeddings, task
        self.outs = [hyper.mlps[g][-1] for g in hyper.GROUPS]
        hidden = [p for g in hyper.GROUPS for layer in hyper.mlps[g][:-1] for p in layer.parameters()]
        self.adam = torch.optim.Adam([{"params": hidden}, {"params": [embeddings], "lr": lr_z}], lr=lr_hidden,
                                     fused=True)
        self.out_group = {"params": [p for o in self.outs for p in (o.weight, o.bias)], "lr": lr_out}
        self.param_groups = [*self.adam.param_groups, self.out_group]
        self.alpha, self.eps = alpha, eps
        self.square_avg = [torch.zeros_like(o.bias) for o in self.outs]

    def zero_grad(self) -> None:
        self.adam.zero_grad()
        for p in self.out_group["params"]:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        z = self.embeddings[self.task()]
        feats = [self.hyper.mlps[g][:-1](z) for g in self.hyper.GROUPS]  # before the hidden layers move
        lr = self.out_group["lr"]
        for out, h, v in zip(self.outs, feats, self.square_avg):
            g = out.bias.grad
            if g is None:
                continue
            v.mul_(self.alpha).addcmul_(g, g, value=1 - self.alpha)
            d = -lr * g / (v.sqrt() + self.eps)
            scale = 1.0 / (1.0 + float(h @ h))
            out.weight.add_(torch.outer(d, h), alpha=scale)
            out.bias.add_(d, alpha=scale)
        self.adam.step()


class ConcordID(Concord):
    """Concord told the teammate at test: the learned embedding instead of the recognised one.  Its
    training is Concord's (the recogniser included), so a Concord run's checkpoints are evaluated as
    Concord (ID) with ``concordctl eval matrix --as concord-id``."""

    algo = "concord-id"
    Config = ConcordConfig
    told_identity = True
    trains_as = "concord"
