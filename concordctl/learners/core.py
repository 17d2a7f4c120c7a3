"""The DOP core shared by every learner, the episode batches it learns from, and the hooks a
learner overrides.

One iteration rolls out ``batch_episodes`` whole episodes in parallel on the batched engine, adds
them to the off-policy buffer, and makes ``updates_per_batch`` updates:

* critic: on-policy TD(lambda) targets on the new batch plus off-policy tree-backup targets on a
  batch replayed from the buffer, both from the target critic, for the decomposed
  ``Q_tot = sum_a k_a(s) Q_a(s, a_a) + b(s)``;
* actor: DOP's ``-mean(k_i * A_i * log pi_i(a_i))`` with ``A_i = Q_i(a_i) - sum_a pi_i(a) Q_i(a)``,
  where ``pi`` is the epsilon-mixed policy, plus whatever the continual strategy adds.

A learner (one module each: ``learners/<name>.py``, its class beside its config dataclass,
registered in :mod:`concordctl.learners.registry`) overrides the hooks of :class:`Learner` that are
listed, with their types, in ``docs/learners.md`` ("The learner contract").
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from concordctl.learners.config import CoreConfig
from concordctl.compact import compact, sparse_linear
from concordctl.learners.nets import (Actor, ActorParams, DecomposedCritic, actor_sequence, actor_step,
                                     actor_step_groups)


@dataclass
class Batch:
    """Whole episodes, time first: ``records [T, B, ...]`` (compact states), the AI agents' and the
    teammates' actions ``[T, B, n]``, the training reward and the sparse reward ``[T, B]``, and
    which task's teammate played env b (``members [B]``)."""

    records: np.ndarray
    ai_actions: np.ndarray
    tm_actions: np.ndarray
    reward: np.ndarray
    sparse: np.ndarray
    members: np.ndarray

    @property
    def episodes(self) -> int:
        return self.records.shape[1]

    def head(self, T: int) -> "Batch":
        """The first ``T`` steps of every episode."""
        return Batch(self.records[:T], self.ai_actions[:T], self.tm_actions[:T], self.reward[:T], self.sparse[:T],
                     self.members)

    def take(self, idx: np.ndarray) -> "Batch":
        return Batch(self.records[:, idx], self.ai_actions[:, idx], self.tm_actions[:, idx], self.reward[:, idx],
                     self.sparse[:, idx], self.members[idx])

    @staticmethod
    def cat(batches: list["Batch"]) -> "Batch":
        return Batch(*(np.concatenate([getattr(b, f) for b in batches], axis=1) for f in
                       ("records", "ai_actions", "tm_actions", "reward", "sparse")),
                     np.concatenate([b.members for b in batches]))


@dataclass
class StepContext:
    """What an actor step hands the hooks ``extra_loss`` and ``before_actor_update``: the env the
    batch was played in (to decode replayed records and their masks), the task whose actor is
    stepped, the actor's parameters (the tensors the step's gradients land on), and the size of the
    step's policy-gradient signal: the root mean square of ``k_i * A_i`` over its steps (a plain
    number, no gradient), which a term in log-likelihood units can be scaled by to be commensurate
    with the actor loss (CLEAR's ``clear_clone_scale``)."""

    env: Any
    task: int
    params: list[torch.Tensor]
    signal: float = 1.0


@dataclass
class Probe:
    """The episodes one checkpoint played before its test episodes, as its ``test_probe`` asked:
    ``draws`` independent sets of ``episodes`` with each player in turn (player-major, then draw:
    envs ``(p * draws + d) * episodes ...`` played player ``p`` for draw ``d``), in ``env`` (to
    decode the records), with the teammates' actions ``[T, E, n_tm]``.  Each draw serves an equal,
    consecutive share of the player's test envs."""

    env: Any
    records: np.ndarray
    tm_actions: np.ndarray
    episodes: int
    draws: int = 1


@dataclass
class TestPolicy:
    """How one checkpoint plays a batch of test envs: ``groups`` of ``(actor parameters, first env,
    end env)`` over consecutive envs (shared or, with a leading batch axis, per env), the extra
    actor input per env ``[B, extra_dim]`` (None when it has none), and JSON ``records`` to keep
    beside the matrix (``eval/<name>.json``, the last checkpoint's; Concord: its embeddings)."""

    groups: list[tuple[ActorParams, int, int]]
    extra: torch.Tensor | None = None
    records: dict[str, Any] = field(default_factory=dict)


def runs_of(keys: np.ndarray) -> list[tuple[int, int, int]]:
    """``(key, start, stop)`` for every run of equal consecutive ``keys``."""
    keys = np.asarray(keys)
    cut = np.flatnonzero(np.diff(keys)) + 1
    starts, stops = np.r_[0, cut], np.r_[cut, len(keys)]
    return [(int(keys[a]), int(a), int(b)) for a, b in zip(starts, stops)]


class EpisodeBuffer:
    """A ring of whole episodes stored compactly (cell codes, small integer actions)."""

    def __init__(self, capacity: int, horizon: int, record_shape: tuple, record_dtype, n_ai: int, n_tm: int):
        self.capacity, self.size, self.next = capacity, 0, 0
        self.records = np.empty((capacity, horizon) + tuple(record_shape), dtype=record_dtype)
        self.ai_actions = np.empty((capacity, horizon, n_ai), dtype=np.int8)
        self.tm_actions = np.empty((capacity, horizon, n_tm), dtype=np.int8)
        self.reward = np.empty((capacity, horizon), dtype=np.float32)
        self.sparse = np.empty((capacity, horizon), dtype=np.float32)
        self.members = np.empty(capacity, dtype=np.int64)

    def clear(self) -> None:
        self.size = self.next = 0

    def add(self, b: Batch) -> None:
        for e in range(b.episodes):
            i = self.next
            self.records[i] = b.records[:, e]
            self.ai_actions[i] = b.ai_actions[:, e]
            self.tm_actions[i] = b.tm_actions[:, e]
            self.reward[i] = b.reward[:, e]
            self.sparse[i] = b.sparse[:, e]
            self.members[i] = b.members[e]
            self.next = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        idx = rng.integers(self.size, size=n)
        return Batch(self.records[idx].swapaxes(0, 1), self.ai_actions[idx].swapaxes(0, 1).astype(np.int64),
                     self.tm_actions[idx].swapaxes(0, 1).astype(np.int64), self.reward[idx].T, self.sparse[idx].T,
                     self.members[idx])


def epsilon_at(cfg: CoreConfig, steps: int) -> float:
    frac = min(1.0, steps / max(cfg.epsilon_steps, 1))
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


def mixed_probs(logits: torch.Tensor, eps: float, avail: torch.Tensor | None = None) -> torch.Tensor:
    """The epsilon-mixed policy; with availability masks ``avail`` (bool, like ``logits``) both the
    softmax and the uniform share cover only the available actions (as PyMARL's selectors do)."""
    if avail is None:
        return (1 - eps) * torch.softmax(logits, -1) + eps / logits.shape[-1]
    a = avail.to(logits.dtype)
    return (1 - eps) * torch.softmax(logits.masked_fill(~avail, -1e9), -1) + eps * a / a.sum(-1, keepdim=True)


def uniform_cross_entropy(logits: torch.Tensor, avail: torch.Tensor | None, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean cross-entropy ``-mean_a log pi(a)`` of the uniform distribution over the available
    actions to the (unmixed) policy of ``logits`` ``[..., A]``, over the steps ``mask`` keeps.

    As a penalty it keeps every action alive: its gradient on an action's logit is
    ``pi(a) - 1/A``, which does not vanish as ``pi(a)`` goes to 0, where the entropy's does."""
    if avail is None:
        return masked_mean(-torch.log_softmax(logits, -1).mean(-1), mask)
    logp = torch.log_softmax(logits.masked_fill(~avail, -1e9), -1)
    a = avail.to(logits.dtype)
    return masked_mean(-(logp * a).sum(-1) / a.sum(-1).clamp_min(1.0), mask)


def weighted_drift(params, star: dict[str, torch.Tensor],
                   importance: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """``sum_i w_i (theta_i - theta*_i)^2`` over ``params`` (``(name, parameter)`` pairs), with the
    weights ``importance`` (EWC's Fisher information, MAS's Omega) or 1 (L2): the penalty of the
    continual strategies that hold the actor near its earlier weights."""
    loss = torch.zeros(())
    for name, p in params:
        drift = (p - star[name]) ** 2
        loss = loss + (drift if importance is None else importance[name] * drift).sum()
    return loss


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``x``; with ``mask`` (0/1, broadcast to ``x``) the mean over the entries it keeps."""
    if mask is None:
        return x.mean()
    m = mask.expand_as(x)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def td_lambda_targets(reward: torch.Tensor, q_next: torch.Tensor, gamma: float, lam: float,
                      valid: torch.Tensor | None = None) -> torch.Tensor:
    """On-policy TD(lambda) returns ``[T, B]``; ``q_next[t]`` is the target ``Q_tot`` at step t
    (the episode ends after the last step, or, with ``valid [T, B]`` (1 while the episode runs, 0
    after it ended), after its last valid step)."""
    T = reward.shape[0]
    y = torch.empty_like(reward)
    y[T - 1] = reward[T - 1]
    for t in range(T - 2, -1, -1):
        nxt = (1 - lam) * q_next[t + 1] + lam * y[t + 1]
        y[t] = reward[t] + gamma * (nxt if valid is None else nxt * valid[t + 1])
    return y


def tree_backup_targets(reward: torch.Tensor, q_taken: torch.Tensor, v: torch.Tensor, c: torch.Tensor,
                        gamma: float, steps: int, valid: torch.Tensor | None = None) -> torch.Tensor:
    """n-step tree-backup targets ``[T, B]``: ``Q'(s_t, a_t) + sum_k gamma^(k-t) (prod_{j=t+1..k} c_j) delta_k``
    with ``delta_k = r_k + gamma V'(s_{k+1}) - Q'(s_k, a_k)`` and the traces ``c_j = lambda pi(a_j | s_j)``;
    with ``valid`` the steps after an episode's end contribute nothing (and its last step has V' = 0 next)."""
    T = reward.shape[0]
    v_next = torch.cat([v[1:], torch.zeros_like(v[:1])])
    if valid is not None:
        v_next = v_next * torch.cat([valid[1:], torch.zeros_like(valid[:1])])
    delta = reward + gamma * v_next - q_taken
    if valid is not None:
        delta = delta * valid
    y = q_taken + delta
    coef = torch.ones_like(delta)
    for m in range(1, steps):
        if m >= T:
            break
        coef = coef[:-1] * gamma * c[m:]  # coef[t] = prod_{j=1..m} gamma c_{t+j}
        y[:-m] = y[:-m] + coef * delta[m:]
    return y


class Learner:
    """DOP with a GRU actor and the human-aware decomposed critic; continual strategies subclass it.

    ``algo`` names the learner; ``told_identity`` says whether it is told the teammate at test
    (Oracle, Concord (ID)); ``multitask`` whether it trains on all teammates at once (Oracle);
    ``trains_as`` names the learner whose training this one's is, step for step (Concord (ID):
    Concord's, it differs only at test), so that one's checkpoints are evaluated as this one by
    ``concordctl eval matrix --as`` without training it again.
    """

    algo = "vanilla"
    told_identity = False
    multitask = False
    trains_as: str | None = None
    after_task_name = "the end of the teammate"  # what ``after_task`` does, in words (for the run's log)
    after_task_part = "after_task"  # and the name of its share of the run's seconds

    Config: type[CoreConfig] = CoreConfig  # the settings this learner reads (a subclass adds its own)

    def __init__(self, cfg: CoreConfig, env_info: dict, n_tasks: int, seed: int):
        self.cfg, self.n_tasks, self.seed = self.Config.of(cfg), n_tasks, seed
        self.obs_dim, self.state_dim = env_info["obs_dim"], env_info["state_dim"]
        self.n_ai, self.n_tm, self.n_actions = env_info["n_ai"], env_info["n_teammates"], env_info["n_actions"]
        self.n_critic = self.n_ai + (self.n_tm if cfg.human_critic else 0)
        torch.manual_seed(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.actor_in = self.obs_dim + self.n_actions + self.n_ai + self.extra_dim()
        self._input_table = torch.zeros(self.n_ai * (self.n_actions + 1), self.n_actions + self.n_ai)
        for i in range(self.n_ai):
            for a in range(self.n_actions + 1):
                row = self._input_table[i * (self.n_actions + 1) + a]
                if a:
                    row[a - 1] = 1.0
                row[self.n_actions + i] = 1.0
        self.build_actor()
        self.critic = self._new_critic()
        self.target = copy.deepcopy(self.critic)
        self.task = 0  # 0-based index of the task being learned
        self.episodes_since_target = 0
        self.rng = np.random.default_rng(seed)
        # seconds spent by part (critic, actor, and what strategies add), for the run's throughput report
        self.timings: dict[str, float] = {}
        # called as phase_progress(name, done, total) by phases after a teammate that take seconds
        self.phase_progress = None

    def _tick(self, part: str, since: float) -> float:
        """Add the seconds since ``since`` to ``part``; returns now."""
        now = time.perf_counter()
        self.timings[part] = self.timings.get(part, 0.0) + now - since
        return now

    def _phase(self, name: str, done: int, total: int) -> None:
        if self.phase_progress is not None:
            self.phase_progress(name, done, total)

    def _new_critic(self) -> DecomposedCritic:
        """A freshly initialised decomposed critic (from the global torch generator)."""
        return DecomposedCritic(self.state_dim + self.critic_extra_dim(), self.n_critic, self.n_actions,
                                self.cfg.critic_hidden, bf16=self.cfg.resolved().bf16 == "true")

    # ------------------------------------------------------------------ hooks a strategy overrides
    def extra_dim(self) -> int:
        """Width of extra actor input (Oracle: a one-hot of the teammate)."""
        return 0

    def critic_extra_dim(self) -> int:
        """Width of extra critic input (Oracle with ``critic_task_input``: the teammate's one-hot)."""
        return 0

    def critic_state(self, state: torch.Tensor, members: np.ndarray) -> torch.Tensor:
        """The critic's input ``[T, B, state_dim + critic_extra_dim]`` for the states of episodes
        whose envs played the tasks ``members [B]`` (the state itself, unless overridden)."""
        return state

    def build_actor(self) -> None:
        self.actor = Actor(self.actor_in, self.cfg.actor_hidden, self.n_actions, self.gen)

    def actor_modules(self) -> list[torch.nn.Module]:
        return [self.actor]

    def actor_params(self, task: int | None = None) -> ActorParams:
        """The actor played during training and when told the teammate ``task``."""
        return self.actor.params()

    def actor_extra(self, members: np.ndarray) -> torch.Tensor | None:
        """Extra actor input per env ``[B, extra_dim]`` (None when there is none)."""
        return None

    def actor_groups(self, members: np.ndarray) -> list[tuple[int, np.ndarray | None]]:
        """Which actor learns from which episodes of a batch whose envs played ``members``: pairs
        ``(task, episode indices)``; ``None`` for all of them (every learner but Oracle with an
        actor per teammate: the current task's actor learns from the whole batch)."""
        return [(self.task, None)]

    def rollout_params(self, members: np.ndarray) -> ActorParams:
        """The actor that plays in training when env b plays task ``members[b]`` (shared
        parameters, or one set per env with a leading batch axis)."""
        return self.actor_params(self.task)

    def make_actor_optimizer(self) -> torch.optim.Optimizer:
        return torch.optim.RMSprop([p for m in self.actor_modules() for p in m.parameters()], lr=self.cfg.lr_actor,
                                   alpha=self.cfg.rms_alpha, eps=self.cfg.rms_eps)

    def extra_loss(self, ctx: StepContext) -> torch.Tensor | None:
        """A loss added to the actor's at every actor step (a regulariser, a cloning loss), or None."""
        return None

    def make_extra_optimizer(self) -> torch.optim.Optimizer | None:
        """An optimiser of its own for ``extra_loss``, stepped after the actor's step (None: the
        extra loss is added to the actor loss and stepped with it)."""
        return None

    def before_actor_update(self, ctx: StepContext) -> None:
        """Called with the actor's gradients of the step's whole loss in place, before they are clipped
        and the optimiser steps (a strategy may change them: A-GEM projects them)."""

    def replay_batch(self, n: int) -> Batch | None:
        """Episodes of earlier teammates mixed into the critic's off-policy batch of ``n`` (CLEAR), or None."""
        return None

    def before_task(self, task: int) -> None:
        """Start learning task ``task``: fresh optimisers, the target critic synchronised, the
        exploration schedule restarted.  Everything here depends only on the saved state and
        (seed, task), so a resumed run continues exactly as an uninterrupted one."""
        self.task = task
        self.episodes_since_target = 0
        s = self.seed * 1000 + task
        torch.manual_seed(s)
        self.gen.manual_seed(s)
        self.rng = np.random.default_rng(s)
        if self.cfg.critic_reset and task > 0 and not self.multitask:  # Oracle's stages meet the same teammates
            self.critic = self._new_critic()
        self.target.load_state_dict(self.critic.state_dict())
        self.opt_critic = torch.optim.RMSprop(self.critic.parameters(), lr=self.cfg.lr_critic, alpha=self.cfg.rms_alpha,
                                              eps=self.cfg.rms_eps)
        self.opt_actor = self.make_actor_optimizer()
        self.opt_extra = self.make_extra_optimizer()

    def anneal(self, fraction_left: float) -> None:
        """With ``lr_anneal``: every optimiser's rate at ``fraction_left`` of the rate it started the
        teammate with (the optimisers are new for every teammate, so a resumed run anneals alike)."""
        if not self.cfg.lr_anneal:
            return
        for opt in (self.opt_critic, self.opt_actor, self.opt_extra):
            if opt is None:
                continue
            for g in opt.param_groups:
                g.setdefault("start_lr", g["lr"])
                g["lr"] = g["start_lr"] * max(0.0, fraction_left)

    def after_task(self, task: int, buffer: EpisodeBuffer, env_factory) -> dict:
        """Called when training on ``task`` ends, before the checkpoint; returns stats to log."""
        return {}

    state_files: tuple[str, ...] = ("weights",)  # the checkpoint's .npz files, as named in ``state()``

    def state(self) -> dict[str, dict[str, np.ndarray]]:
        """Everything a checkpoint holds, by file (``state_files``): arrays only, so a checkpoint is
        read back without unpickling.  ``load_state(state())`` restores the learner exactly."""
        return {"weights": self.arrays()}

    def load_state(self, files: dict[str, dict[str, np.ndarray]], folder: str) -> None:
        """Restore what ``state()`` returned (read back from the checkpoint ``folder``; errors name its files)."""
        self.load_arrays(files["weights"], f"{folder}/weights.npz")

    # ------------------------------------------------------------------ test time (evaluation/matrix.py)
    def test_probe(self, eps: float) -> tuple[ActorParams, float] | None:
        """Episodes this checkpoint plays with every test player before its test episodes (Concord's
        few-shot recognition): ``(the actor that plays them, their share of random actions)`` given
        the test's ``eps``; None (the default): it plays its test episodes straight away."""
        return None

    def test_policy(self, members: np.ndarray, players: Sequence[str], probe: Probe | None = None) -> TestPolicy:
        """How this checkpoint plays test envs of which env b plays player ``members[b]``, an index
        into ``players`` (the stream's teammates first, in stream order, then teammates from outside
        it); ``probe``: the episodes it played first, where ``test_probe`` asked for them.  The
        default: the current teammate's actor (Vanilla, EWC, CLEAR: one actor for everyone)."""
        return TestPolicy([(self.actor_params(self.task), 0, len(members))])

    adapts_in_episode = False  # whether ``test_rollout`` plays the test adapting within each episode

    def test_rollout(self, env, members: np.ndarray, eps: float) -> dict:
        """The test episodes of ``env`` (env b with player ``members[b]``) played adapting within the
        episode (``eval matrix --zero-shot``; Concord recognises the teammate as it plays); only
        called where ``adapts_in_episode``.  Returns the env's episode record (``info["episode"]``)."""
        raise NotImplementedError(f"{self.algo} does not adapt within the test episode")

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything learned, as arrays (module state dicts under prefixes)."""
        out = {}
        for prefix, mod in self.modules().items():
            for k, v in mod.state_dict().items():
                out[f"{prefix}.{k}"] = v.detach().cpu().numpy().copy()
        return out

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critic": self.critic}

    def load_arrays(self, arrays: dict[str, np.ndarray], where: str) -> None:
        from concordctl.errors import ConcordError

        for prefix, mod in self.modules().items():
            want = mod.state_dict()
            got = {}
            for k, v in want.items():
                key = f"{prefix}.{k}"
                if key not in arrays:
                    raise ConcordError(f"{where}: checkpoint lacks array {key!r}")
                a = arrays[key]
                if tuple(a.shape) != tuple(v.shape):
                    raise ConcordError(f"{where}: array {key!r} has shape {tuple(a.shape)}, expected {tuple(v.shape)}")
                got[k] = torch.from_numpy(np.array(a))
            mod.load_state_dict(got)

    # ------------------------------------------------------------------ acting
    def actor_inputs(self, obs_ai: torch.Tensor, prev: torch.Tensor, extra: torch.Tensor | None) -> torch.Tensor:
        """Actor inputs ``[..., B * n_ai, in]`` from AI observations ``[..., B, n_ai, D]``, the previous
        actions ``[..., B, n_ai]`` (-1 before the first) and the extra input ``[B, k]``."""
        lead = obs_ai.shape[:-2]
        # rows of [one-hot of the previous action (none: zeros), one-hot of the agent], per agent
        table = self._input_table
        codes = (prev + 1) + (self.n_actions + 1) * torch.arange(self.n_ai)
        parts = [obs_ai, table[codes]]
        if extra is not None:
            parts.append(extra.unsqueeze(-2).expand(*lead, self.n_ai, extra.shape[-1]))
        x = torch.cat(parts, -1)
        return x.reshape(*lead[:-1], lead[-1] * self.n_ai, x.shape[-1])

    @torch.no_grad()
    def rollout(self, env, members: np.ndarray, eps: float, params: ActorParams | None = None,
                extra: torch.Tensor | None = None, greedy: bool = False,
                groups: list[tuple[ActorParams, int, int]] | None = None,
                on_step=None) -> tuple[Batch, dict]:
        """One whole episode in each of ``env``'s envs; env b plays task ``members[b]``'s teammate.

        ``params`` may hold one actor per env (a leading batch axis), as after test-time
        recognition; or ``groups`` gives several actors, each ``(params, start, stop)`` playing the
        envs ``start:stop`` (evaluation plays many checkpoints and teammates in one batch);
        ``on_step(t)`` is called after every step t.  Returns the batch and the episode statistics of the engine."""
        B, T, n = env.num_envs, env.horizon, self.n_ai
        env.reset(members)
        if groups is None:
            if params is None:
                params = self.rollout_params(members)
            if params["fc1.bias"].dim() == 2 and n > 1:
                params = {k: v.repeat_interleave(n, 0) for k, v in params.items()}
        if extra is None and groups is None:
            extra = self.actor_extra(members)
        stacked = None
        if groups is not None and len(groups) > 1 and len({b - a for _, a, b in groups}) == 1 \
                and [a for _, a, _ in groups] == [k * (groups[0][2] - groups[0][1]) for k in range(len(groups))] \
                and groups[-1][2] == B:  # equal, consecutive groups covering every env: one batched matmul a layer
            stacked = {k: torch.stack([p[k] for p, _, _ in groups]) for k in groups[0][0]}
            G = len(groups)
        records = np.empty((T, B) + tuple(env.record_shape), dtype=env.code_dtype)
        ai_act = np.empty((T, B, n), dtype=np.int64)
        tm_act = np.empty((T, B, env.n_teammates), dtype=np.int64)
        reward = np.empty((T, B), dtype=np.float32)
        sparse = np.empty((T, B), dtype=np.float32)
        h = torch.zeros(B * n, self.cfg.actor_hidden)
        prev = torch.full((B, n), -1, dtype=torch.long)
        info = {}
        for t in range(T):
            rec = env.record()
            records[t] = rec
            obs, _ = env.decode(rec, t)  # the AI agents' views
            x = self.actor_inputs(obs[:, :n], prev, extra)
            if groups is None:
                logits, h = actor_step(params, x, h)
            elif stacked is not None:
                logits, h = actor_step_groups(stacked, x.view(G, -1, x.shape[-1]), h.view(G, -1, h.shape[-1]))
                logits, h = logits.reshape(B * n, -1), h.reshape(B * n, -1)
            else:  # each actor on its envs' rows (agents of an env are consecutive rows)
                logits, h_next = x.new_empty(B * n, self.n_actions), torch.empty_like(h)
                for p, a, b in groups:
                    logits[a * n:b * n], h_next[a * n:b * n] = actor_step(p, x[a * n:b * n], h[a * n:b * n])
                h = h_next
            avail = env.masks(rec)[1]
            if avail is not None:
                avail = avail.reshape(B * n, -1)
            if greedy:
                a = (logits if avail is None else logits.masked_fill(~avail, -1e9)).argmax(-1)
            else:
                a = torch.multinomial(mixed_probs(logits, eps, avail), 1, generator=self.gen).squeeze(-1)
            a_np = a.view(B, n).numpy()
            ai_act[t] = a_np
            tm, sp, sh, done, info = env.step(a_np)
            tm_act[t] = tm
            sparse[t] = sp
            reward[t] = sp + self.cfg.shaped_weight * sh
            prev = a.view(B, n)
            if on_step is not None:
                on_step(t)
            if t + 1 < T and done.all():  # every battle ended early: the rest is padding
                self._pad(env, records, ai_act, tm_act, reward, sparse, t + 1)
                break
        return Batch(records, ai_act, tm_act, reward, sparse, np.asarray(members)), info.get("episode", {})

    @staticmethod
    def _pad(env, records, ai_act, tm_act, reward, sparse, start: int) -> None:
        """Fill steps ``start:`` after every episode ended: the final record (its running flag is
        off), zero rewards, and actions that are available there (so their log-probabilities stay finite)."""
        rec = env.record()
        records[start:] = rec
        avail = env.masks(rec[None])[1][0].numpy()  # [B, n_ai, A]
        ai_act[start:] = avail.argmax(-1)
        tm_act[start:] = 0
        reward[start:] = 0.0
        sparse[start:] = 0.0

    @staticmethod
    def _trim(env, records: np.ndarray) -> int:
        """How many leading steps of a batch hold any running episode (all of them without masks)."""
        valid = env.masks(records)[0]
        return records.shape[0] if valid is None else max(1, int(valid.sum(0).max()))

    # ------------------------------------------------------------------ learning
    def _critic_terms(self, net: DecomposedCritic, state: torch.Tensor, actions: torch.Tensor, cols=None):
        q, k, b = net(state, cols)
        q_taken = q.gather(-1, actions[..., :self.n_critic].unsqueeze(-1)).squeeze(-1)
        return q, k, b, (k * q_taken).sum(-1) + b

    def _sequence_inputs(self, obs: torch.Tensor, ai_actions: torch.Tensor, members: np.ndarray) -> torch.Tensor:
        """Actor inputs ``[T, B * n_ai, in]`` over whole episodes (the previous action shifted in)."""
        prev = torch.cat([torch.full_like(ai_actions[:1], -1), ai_actions[:-1]])
        return self.actor_inputs(obs[..., :self.n_ai, :], prev, self.actor_extra(members))

    def _policy(self, obs: torch.Tensor, ai_actions: torch.Tensor, members: np.ndarray, eps: float,
                params: ActorParams, avail: torch.Tensor | None = None) -> torch.Tensor:
        """Epsilon-mixed policy ``[T, B, n_ai, A]`` of the actor over whole episodes."""
        T, B = obs.shape[:2]
        x, cols = self.sequence_inputs(obs, ai_actions, members)
        logits = actor_sequence(params, x, cols=cols)
        return mixed_probs(logits.view(T, B, self.n_ai, -1), eps, avail)

    def log_likelihood(self, env, b: Batch, params: ActorParams, chunk: int = 0) -> torch.Tensor:
        """Mean log-probability under the actor ``params`` (without epsilon) of the actions the
        AI agents took in ``b``, over the steps its episodes ran (EWC's Fisher, CLEAR's cloning).

        ``chunk`` > 0 (and shorter than the episodes): the gradient flows back ``chunk`` steps at
        most, as in the actor's own steps. The episodes are cut into pieces of ``chunk`` steps,
        each started from the GRU state ``params`` reach there (one pass without gradients over
        whole episodes), so the value is the whole episodes' (up to rounding); steps after the
        last whole piece are left out, as the actor's steps leave them out. Whole episodes (0)
        back-propagate through every step, which costs ``T / chunk`` times the sequential work."""
        T = b.reward.shape[0]
        obs, _ = env.decode(b.records, np.arange(T)[:, None])
        valid, avail = env.masks(b.records)
        a = torch.from_numpy(b.ai_actions)
        if 0 < chunk < T:
            L, B = chunk, a.shape[1]
            logits = actor_sequence(params, *self.piece_inputs(obs, a, b.members, L, params=params))
            pi = mixed_probs(logits.view(L, (T // L) * B, self.n_ai, -1), 0.0,
                             None if avail is None else self._chunks(avail, T, L))
            a = self._chunks(a, T, L)
            valid = None if valid is None else self._chunks(valid, T, L)
        else:
            pi = self._policy(obs, a, b.members, 0.0, params, avail)
        return masked_mean(torch.log(pi.gather(-1, a.unsqueeze(-1)).squeeze(-1).clamp_min(1e-8)),
                           None if valid is None else valid.unsqueeze(-1))

    def learn(self, env, batch: Batch, buffer: EpisodeBuffer, eps: float) -> dict:
        """The updates of one iteration on a new batch (already in the buffer)."""
        cfg = self.cfg
        t0 = time.perf_counter()
        T = self._trim(env, batch.records)
        batch = batch.head(T)
        B = batch.reward.shape[1]
        obs, state = env.decode(batch.records, np.arange(T)[:, None])
        state = self.critic_state(state, batch.members)
        valid, avail = env.masks(batch.records)
        actions = torch.from_numpy(np.concatenate([batch.ai_actions, batch.tm_actions], -1))
        reward = torch.from_numpy(batch.reward) * cfg.reward_scale
        state, cols = compact(state)  # the state features the batch uses, once for every critic pass on it
        with torch.no_grad():
            _, _, _, tq = self._critic_terms(self.target, state, actions, cols)
            y_on = td_lambda_targets(reward, tq, cfg.gamma, cfg.td_lambda, valid)
        off = self._off_policy_targets(env, buffer, B, eps) if cfg.off_policy and buffer.size >= B else None
        stats: dict[str, float] = {}
        before = self._actor_vector()
        t0 = self._tick("critic", t0)  # the targets
        # each actor group's episodes and compact inputs, the same for every pass
        groups = []
        for task, idx in self.actor_groups(batch.members):
            part = (obs, state, actions, valid, avail) if idx is None else \
                tuple(None if x is None else x[:, idx] for x in (obs, state, actions, valid, avail))
            members = batch.members if idx is None else batch.members[idx]
            groups.append((task, members, part, self.sequence_inputs(part[0], part[2], members)))
        t0 = self._tick("actor", t0)
        for _ in range(cfg.updates_per_batch):
            for mb in np.array_split(self.rng.permutation(B), min(cfg.minibatches, B)):
                off_mb = None if off is None else (*(None if x is None else x[:, mb] for x in off[:4]), off[4])
                stats.update(self._critic_step(state[:, mb], actions[:, mb], y_on[:, mb], off_mb,
                                               None if valid is None else valid[:, mb], cols))
            t0 = self._tick("critic", t0)
            for task, members, part, inputs in groups:
                stats.update(self._actor_steps(env, eps, task, members, *part, cols, inputs=inputs))
            t0 = self._tick("actor", t0)
        after = self._actor_vector()
        # the size of the current teammate's actor and how far this iteration moved it (for a generated
        # actor: the generated weights), in the run's curves
        stats["actor_norm"] = float(after.norm())
        stats["actor_update"] = float((after - before).norm())
        self.episodes_since_target += B
        if self.episodes_since_target >= cfg.target_update_episodes:
            self.target.load_state_dict(self.critic.state_dict())
            self.episodes_since_target = 0
        return stats

    @torch.no_grad()
    def _actor_vector(self) -> torch.Tensor:
        """The parameters of the current teammate's actor as one vector."""
        p = self.actor_params(self.task)
        return torch.cat([p[k].reshape(-1) for k in sorted(p)])

    def _critic_step(self, state, actions, y_on, off, valid=None, cols=None) -> dict:
        """One critic step on a minibatch of the new episodes and as many replayed ones
        (``off = (state, actions, targets, valid, cols)``); steps after an episode's end do not count.
        With ``cols`` the states are compact (:func:`compact`)."""
        q_tot = self._critic_terms(self.critic, state, actions, cols)[3]
        loss_on = masked_mean((q_tot - y_on) ** 2, valid)
        loss_off = torch.zeros(())
        if off is not None:
            off_state, off_actions, off_y, off_valid, off_cols = off
            loss_off = masked_mean((self._critic_terms(self.critic, off_state, off_actions, off_cols)[3] - off_y) ** 2,
                                   off_valid)
        self.opt_critic.zero_grad()
        (loss_on + loss_off).backward()
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.cfg.grad_clip)
        self.opt_critic.step()
        return {"loss_critic": loss_on.item(), "loss_critic_off": loss_off.item()}

    def _chunks(self, x: torch.Tensor, T: int, L: int) -> torch.Tensor:
        """``[T, B, ...]`` -> ``[L, C * B, ...]``: consecutive pieces of L steps (C = T / L), chunk-major."""
        C = T // L
        return x[:C * L].reshape(C, L, *x.shape[1:]).transpose(0, 1).reshape(L, C * x.shape[1], *x.shape[2:])

    @torch.no_grad()
    def sequence_inputs(self, obs, actions, members) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The compact actor inputs over whole episodes, ``[T, B * n_ai, in]``, and their features
        ``cols`` (:func:`compact`), from the episodes' actions ``[T, B, n]`` (the AI agents' first):
        what :meth:`piece_inputs` cuts into pieces and the whole-episode policies read."""
        return compact(self._sequence_inputs(obs, actions[..., :self.n_ai], members))

    @torch.no_grad()
    def piece_inputs(self, obs, actions, members, L: int, task: int | None = None,
                     inputs: tuple[torch.Tensor, torch.Tensor | None] | None = None,
                     params: ActorParams | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Actor inputs cut into pieces of L steps, ``[L, C * B * n_ai, in]``, the GRU state
        task ``task``'s actor (the current one's by default; or the actor ``params``) has at each
        piece's start, ``[C * B * n_ai, H]`` (from one pass over whole episodes); the inputs are
        compact, with the features ``cols`` (:func:`compact`). ``inputs``: :meth:`sequence_inputs`
        of the same episodes, computed once for several passes (None: computed here)."""
        T = obs.shape[0]
        x, cols = inputs if inputs is not None else self.sequence_inputs(obs, actions, members)  # [T, B * n_ai, in]
        if params is None:
            params = self.actor_params(self.task if task is None else task)
        h0 = self._piece_starts(params, x, cols, L)
        return self._chunks(x, T, L), h0, cols

    def _piece_starts(self, p: ActorParams, x: torch.Tensor, cols: torch.Tensor | None, L: int) -> torch.Tensor:
        """The GRU state the actor ``p`` has at the start of each piece of L steps of the whole
        sequences ``x [T, B * n_ai, in]``: ``[C * B * n_ai, H]``, piece-major, then env, then agent
        (as :meth:`_chunks` orders the pieces)."""
        T, C = x.shape[0], x.shape[0] // L
        y = F.relu(sparse_linear(x, p["fc1.weight"], p["fc1.bias"], cols))
        out, _ = torch._VF.gru(y, x.new_zeros(1, x.shape[1], self.cfg.actor_hidden),
                               [p["gru.weight_ih"], p["gru.weight_hh"], p["gru.bias_ih"], p["gru.bias_hh"]],
                               True, 1, 0.0, False, False, False)
        h_before = torch.cat([torch.zeros_like(out[:1]), out[:-1]])  # the GRU state each step starts from
        return h_before[torch.arange(C) * L].reshape(C * x.shape[1], -1)

    def _actor_steps(self, env, eps: float, task: int, members, obs, state, actions, valid=None, avail=None,
                     state_cols=None, inputs=None) -> dict:
        """``actor_minibatches`` actor steps of task ``task``'s actor on the batch, by truncated
        back-propagation through time.

        The episodes are cut into pieces of ``actor_chunk`` steps, each started from the GRU state the
        current actor reaches there (one forward pass without gradients over whole episodes); each
        step learns from a random share of the pieces.  DOP's loss uses the critic's current values."""
        cfg = self.cfg
        T, B = obs.shape[:2]
        L = min(cfg.actor_chunk, T)
        C = T // L
        with torch.no_grad():
            q, k, _ = self.critic(state, state_cols)
        xc, h0, x_cols = self.piece_inputs(obs, actions, members, L, task, inputs)
        qc, kc = self._chunks(q[:, :, :self.n_ai], T, L), self._chunks(k[:, :, :self.n_ai], T, L)
        ac = self._chunks(actions[..., :self.n_ai], T, L)  # [L, C * B, n_ai]
        vc = None if valid is None else self._chunks(valid, T, L)  # [L, C * B]
        avc = None if avail is None else self._chunks(avail, T, L)  # [L, C * B, n_ai, A]
        pieces = C * B
        stats: dict[str, float] = {}
        for sel in np.array_split(self.rng.permutation(pieces), min(cfg.actor_minibatches, pieces)):
            sel_t = torch.from_numpy(sel)
            rows = (sel_t[:, None] * self.n_ai + torch.arange(self.n_ai)).reshape(-1)  # their agents' rows
            params = self.actor_params(task)
            logits = actor_sequence(params, xc[:, rows], h0[rows], x_cols)
            pi = mixed_probs(logits.view(L, len(sel), self.n_ai, -1), eps, None if avc is None else avc[:, sel_t])
            q_ai, k_ai, a_ai = qc[:, sel_t], kc[:, sel_t], ac[:, sel_t].unsqueeze(-1)
            log_pi = torch.log(pi.gather(-1, a_ai).squeeze(-1))
            adv = q_ai.gather(-1, a_ai).squeeze(-1) - (pi.detach() * q_ai).sum(-1)
            m = None if vc is None else vc[:, sel_t].unsqueeze(-1)  # [L, n, 1]: the steps episodes ran
            weighted = k_ai * adv
            adv_scale = masked_mean(weighted.detach() ** 2, m).sqrt()  # in the curves: the actor's signal
            loss_a = -masked_mean(weighted * log_pi, m)
            neg_entropy = masked_mean((pi * torch.log(pi.clamp_min(1e-30))).sum(-1), m)
            total = loss_a
            if cfg.entropy_coef:
                bonus = neg_entropy if cfg.entropy_form == "entropy" else \
                    uniform_cross_entropy(logits.view(L, len(sel), self.n_ai, -1),
                                          None if avc is None else avc[:, sel_t], m)
                total = total + cfg.entropy_coef * bonus
            actor_params = [p for m in self.actor_modules() for p in m.parameters()]
            ctx = StepContext(env, task, actor_params, float(adv_scale))
            extra = self.extra_loss(ctx) if self.opt_extra is None else None
            if extra is not None:
                total = total + extra
            self.opt_actor.zero_grad()
            total.backward()
            self.before_actor_update(ctx)
            grad_norm = torch.nn.utils.clip_grad_norm_(actor_params, cfg.grad_clip)
            self.opt_actor.step()
            if self.opt_extra is not None:
                extra = self.extra_step(ctx)
            stats = {"loss_actor": loss_a.item(), "entropy": -neg_entropy.item(), "adv_rms": adv_scale.item(),
                     "grad_actor": float(grad_norm)}
            if extra is not None:
                stats["loss_extra"] = extra.item()
        return stats

    def extra_step(self, ctx: StepContext) -> torch.Tensor | None:
        """One step of ``opt_extra`` on ``extra_loss`` at the current parameters (after the
        actor's step); returns the loss it stepped on."""
        extra = self.extra_loss(ctx)
        if extra is not None:
            params = ctx.params
            self.opt_extra.zero_grad()
            extra.backward()
            torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
            self.opt_extra.step()
        return extra

    def _replay_policy(self, obs, ai_actions, members, eps: float, avail) -> torch.Tensor:
        """The current policy ``[T, B, n_ai, A]`` on replayed episodes: each episode's under the
        actor that learns from it (``actor_groups``)."""
        groups = self.actor_groups(members)
        if len(groups) == 1 and groups[0][1] is None:
            return self._policy(obs, ai_actions, members, eps, self.actor_params(groups[0][0]), avail)
        pi = obs.new_empty(obs.shape[0], obs.shape[1], self.n_ai, self.n_actions)
        for task, idx in groups:  # several groups: each names its episodes
            i = torch.from_numpy(idx)
            pi[:, i] = self._policy(obs[:, i], ai_actions[:, i], members[i.numpy()], eps, self.actor_params(task),
                                    None if avail is None else avail[:, i])
        return pi

    def _off_policy_targets(self, env, buffer: EpisodeBuffer, n: int, eps: float):
        """``n`` replayed episodes (CLEAR mixes in old ones) with their tree-backup targets from the
        target critic and the current policy: ``(state, actions, targets)``, time first."""
        cfg = self.cfg
        replay = self.replay_batch(n)
        if replay is not None:
            sample = Batch.cat([buffer.sample(n - replay.episodes, self.rng), replay])
        else:
            sample = buffer.sample(n, self.rng)
        T = self._trim(env, sample.records)
        sample = sample.head(T)
        obs, state = env.decode(sample.records, np.arange(T)[:, None])
        state = self.critic_state(state, sample.members)
        valid, avail = env.masks(sample.records)
        actions = torch.from_numpy(np.concatenate([sample.ai_actions, sample.tm_actions], -1))
        with torch.no_grad():
            pi = self._replay_policy(obs, actions[..., :self.n_ai], sample.members, eps, avail)
            state, cols = compact(state)
            tq, tk, tb, tq_tot = self._critic_terms(self.target, state, actions, cols)
            tq_taken = tq.gather(-1, actions[..., :self.n_critic].unsqueeze(-1)).squeeze(-1)
            v_ai = (pi * tq[..., :self.n_ai, :]).sum(-1)  # expected AI values under the current policy
            v = (tk[..., :self.n_ai] * v_ai).sum(-1) + (tk[..., self.n_ai:] * tq_taken[..., self.n_ai:]).sum(-1) + tb
            c = cfg.tb_lambda * pi.gather(-1, actions[..., :self.n_ai].unsqueeze(-1)).squeeze(-1).prod(-1)
            y = tree_backup_targets(torch.from_numpy(sample.reward) * cfg.reward_scale, tq_tot, v, c, cfg.gamma,
                                    cfg.tb_steps, valid)
        return state, actions, y, valid, cols
