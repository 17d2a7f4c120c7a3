"""PPO on the batched engine: self-play, and MEP populations trained with a population-entropy bonus.

One trainer covers both: a population of ``members`` policies, each playing itself in its own
block of envs.  With ``alpha > 0`` every member's reward gets the MEP bonus
``alpha * -log pbar(a_t | s_t)``, ``pbar`` being the mean over the population of the probability of
the action taken (Zhao et al. 2023; FACTS 2); with one member and ``alpha = 0`` it is plain
self-play PPO.  Both chefs of an env are played by the member; each chef's reward is the team's
sparse reward plus its own shaped reward, the shaping weight annealed linearly to 0 over
``shaping_horizon`` env steps (Carroll et al. 2019).

Everything is seeded; the same seed and config give the same weights on the same machine.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import torch
from torch import nn

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.zoo.policies import MLPPolicy, to_arrays


@dataclass
class PPOConfig:
    envs_per_member: int = 64
    rollout: int = 100  # steps per env between updates
    total_steps: int = 1_000_000  # env steps per member
    lr: float = 5e-4
    lr_anneal: bool = True  # decay the learning rate linearly to 0 over the run (steadier final policies)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 4
    minibatches: int = 8
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    shaping_horizon: int = 500_000  # env steps over which the shaped reward fades to 0
    alpha: float = 0.0  # MEP population-entropy bonus weight
    horizon: int = 400
    eval_every: int = 10  # updates between checkpoint evaluations
    eval_episodes: int = 8
    threads: int = 1  # torch threads while training (a small MLP gains nothing from more, and
    # several threads contend badly on a loaded 2-core machine)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


class ValueHead(nn.Module):
    """The critic: a linear value on the actor's last hidden layer (actor and critic share the
    trunk, which halves the cost of learning; only the actor is stored in the zoo)."""

    def __init__(self, actor: MLPPolicy):
        super().__init__()
        self.actor = actor
        self.value = nn.Linear(actor.hidden[-1] if actor.hidden else int(np.prod(actor.obs_shape)), 1)

    def both(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.actor.body(obs.reshape(obs.shape[0], -1))
        return self.actor.head(h), self.value(h).squeeze(-1)


@dataclass
class Checkpoint:
    step: int  # env steps of this member so far
    params: dict[str, np.ndarray]
    sparse_return: float  # mean self-play sparse return (sampled actions)
    sparse_std: float


@dataclass
class MemberResult:
    checkpoints: list[Checkpoint] = field(default_factory=list)
    curve: list[dict] = field(default_factory=list)  # per update: step, train return, losses


def _obs_tensor(obs: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(obs.astype(np.float32, copy=False))


def train_population(layout: str, members: int, config: PPOConfig, seed: int = 0,
                     progress: Callable[[int, int, dict], None] | None = None) -> tuple[list[MLPPolicy], list[MemberResult], dict]:
    """Train ``members`` policies (self-play each, MEP bonus if ``config.alpha``); returns the final
    actors, per-member checkpoints (evaluated every ``eval_every`` updates, the first at step 0)
    and timing.  ``progress(done_steps, total_steps, info)`` is called after every update."""
    cfg = config
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _train(layout, members, cfg, seed, progress)
    finally:
        torch.set_num_threads(threads)


def _train(layout, members, cfg, seed, progress):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    E, M, T = cfg.envs_per_member, members, cfg.rollout
    env = OvercookedVecEnv(layout, num_envs=E * M, horizon=cfg.horizon, seed=seed, obs="lossless")
    obs_shape = env.encode("lossless").shape[2:]
    actors = [MLPPolicy(obs_shape, cfg.hidden) for _ in range(M)]
    critics = [ValueHead(a) for a in actors]
    opts = [torch.optim.Adam(c.parameters(), lr=cfg.lr, eps=1e-5) for c in critics]
    results = [MemberResult() for _ in range(M)]
    updates = max(1, cfg.total_steps // (E * T))
    obs = env.reset()
    n = 2 * E  # samples per member per step (both chefs)
    steps_done = 0
    ep_returns: list[list[float]] = [[] for _ in range(M)]
    t_rollout = t_learn = t_eval = 0.0

    def evaluate(member: int) -> tuple[float, float]:
        from concordctl.zoo.play import Team, self_play

        res = self_play(layout, Team([actors[member]], ["lossless"]), 0, episodes=cfg.eval_episodes,
                        horizon=cfg.horizon, seed=int(rng.integers(2**31)))
        return float(res.sparse_return.mean()), float(res.sparse_return.std())

    def checkpoint(step: int) -> None:
        nonlocal t_eval
        t0 = time.perf_counter()
        for m in range(M):
            mean, std = evaluate(m)
            results[m].checkpoints.append(Checkpoint(step, to_arrays(actors[m]), mean, std))
        t_eval += time.perf_counter() - t0

    checkpoint(0)
    for update in range(updates):
        frac = steps_done / max(cfg.shaping_horizon, 1)
        shaping = max(0.0, 1.0 - frac)
        if cfg.lr_anneal:
            for opt in opts:
                for group in opt.param_groups:
                    group["lr"] = cfg.lr * (1.0 - update / updates)
        t0 = time.perf_counter()
        buf_obs = np.empty((T, M, n) + tuple(obs_shape), dtype=np.uint8)
        buf_act = np.empty((T, M, n), dtype=np.int64)
        buf_logp = np.empty((T, M, n), dtype=np.float32)
        buf_val = np.empty((T + 1, M, n), dtype=np.float32)
        buf_rew = np.empty((T, M, n), dtype=np.float32)
        buf_done = np.empty((T, M, n), dtype=np.float32)
        with torch.no_grad():
            for t in range(T):
                # [E*M, 2, ...] -> per member [2E] (env-major, then chef)
                o = obs.reshape(M, E * 2, *obs_shape)
                buf_obs[t] = o
                acts = np.empty((M, n), dtype=np.int64)
                probs_all = []
                for m in range(M):
                    x = _obs_tensor(o[m])
                    logits, value = critics[m].both(x)
                    p = torch.softmax(logits, -1)
                    a = torch.multinomial(p, 1, generator=gen).squeeze(-1)
                    acts[m] = a.numpy()
                    buf_logp[t, m] = torch.log(p.gather(1, a[:, None]).squeeze(1) + 1e-12).numpy()
                    buf_val[t, m] = value.numpy()
                    if cfg.alpha > 0:
                        probs_all.append((x, a))
                if cfg.alpha > 0:  # MEP bonus: -log of the population's mean probability of the taken action
                    for m, (x, a) in enumerate(probs_all):
                        pbar = torch.zeros(n)
                        for j in range(M):
                            pbar += torch.softmax(actors[j](x), -1).gather(1, a[:, None]).squeeze(1)
                        bonus = -torch.log(pbar / M + 1e-8)
                        buf_rew[t, m] = cfg.alpha * bonus.numpy()
                else:
                    buf_rew[t] = 0.0
                buf_act[t] = acts
                obs, reward, done, info = env.step(acts.reshape(M * E, 2))
                shaped = info["shaped_reward_by_agent"].reshape(M, E * 2)
                team = np.repeat(reward.reshape(M, E), 2, axis=1)
                buf_rew[t] += team + shaping * shaped
                buf_done[t] = np.repeat(done.reshape(M, E), 2, axis=1)
                if "episode" in info:
                    ids = info["episode"]["env_ids"]
                    for i, r in zip(ids, info["episode"]["sparse_return"]):
                        ep_returns[i // E].append(float(r))
            o = obs.reshape(M, E * 2, *obs_shape)
            for m in range(M):
                buf_val[T, m] = critics[m].both(_obs_tensor(o[m]))[1].numpy()
        t_rollout += time.perf_counter() - t0
        t0 = time.perf_counter()
        # GAE per member
        adv = np.zeros((T, M, n), dtype=np.float32)
        last = np.zeros((M, n), dtype=np.float32)
        for t in reversed(range(T)):
            nonterm = 1.0 - buf_done[t]
            delta = buf_rew[t] + cfg.gamma * buf_val[t + 1] * nonterm - buf_val[t]
            last = delta + cfg.gamma * cfg.gae_lambda * nonterm * last
            adv[t] = last
        ret = adv + buf_val[:T]
        info_m = []
        for m in range(M):
            X = torch.from_numpy(buf_obs[:, m].reshape(T * n, *obs_shape).astype(np.float32))
            A = torch.from_numpy(buf_act[:, m].reshape(-1))
            LP = torch.from_numpy(buf_logp[:, m].reshape(-1))
            ADV = torch.from_numpy(adv[:, m].reshape(-1))
            RET = torch.from_numpy(ret[:, m].reshape(-1))
            ADV = (ADV - ADV.mean()) / (ADV.std() + 1e-8)
            N = X.shape[0]
            mb = N // cfg.minibatches
            for _ in range(cfg.epochs):
                perm = torch.randperm(N, generator=gen)
                for k in range(cfg.minibatches):
                    idx = perm[k * mb:(k + 1) * mb]
                    logits, v = critics[m].both(X[idx])
                    logp_all = torch.log_softmax(logits, -1)
                    logp = logp_all.gather(1, A[idx, None]).squeeze(1)
                    ratio = torch.exp(logp - LP[idx])
                    a_ = ADV[idx]
                    pg = -torch.min(ratio * a_, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * a_).mean()
                    ent = -(logp_all.exp() * logp_all).sum(-1).mean()
                    vloss = ((v - RET[idx]) ** 2).mean()
                    loss = pg + cfg.value_coef * vloss - cfg.entropy_coef * ent
                    opts[m].zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(critics[m].parameters(), cfg.max_grad_norm)
                    opts[m].step()
            recent = ep_returns[m][-E:]
            info_m.append({"policy_loss": float(pg.detach()), "value_loss": float(vloss.detach()),
                           "entropy": float(ent.detach()),
                           "train_return": float(np.mean(recent)) if recent else None})
        t_learn += time.perf_counter() - t0
        steps_done += E * T
        for m in range(M):
            results[m].curve.append({"step": steps_done, "shaping": shaping, **info_m[m]})
        if (update + 1) % cfg.eval_every == 0 or update == updates - 1:
            checkpoint(steps_done)
        if progress is not None:
            progress(steps_done, updates * E * T, {"train_return": [i["train_return"] for i in info_m]})
    timing = {"rollout_s": t_rollout, "learn_s": t_learn, "eval_s": t_eval,
              "env_steps": steps_done * M,
              "env_steps_per_s": steps_done * M / max(t_rollout + t_learn, 1e-9)}
    return actors, results, timing


def pick_checkpoints(cps: list[Checkpoint]) -> dict[str, Checkpoint]:
    """init (step 0), mid (the return closest to half the final one) and final (the last) - FACTS 2."""
    final = cps[-1]
    half = final.sparse_return / 2
    mid = min(cps[1:-1] or cps[:1], key=lambda c: (abs(c.sparse_return - half), c.step))
    return {"init": cps[0], "mid": mid, "final": final}


# env steps per member (and the PPO settings) of each build budget
BUDGETS: dict[str, dict] = {
    "quick": {"total_steps": 160_000, "envs_per_member": 32, "shaping_horizon": 160_000, "eval_every": 10,
              "lr": 1e-3, "lr_anneal": False},  # learns something in a minute; for tests and the quick start
    "default": {"total_steps": 4_000_000, "envs_per_member": 64, "shaping_horizon": 2_500_000, "eval_every": 25},
    "paper": {"total_steps": 10_000_000, "envs_per_member": 128, "shaping_horizon": 5_000_000, "eval_every": 40},
}


def budget_config(budget: str, **overrides) -> PPOConfig:
    """The PPO config of a named budget, or of a number of env steps per member."""
    from concordctl.errors import ConcordError

    if budget in BUDGETS:
        params = dict(BUDGETS[budget])
    else:
        try:
            steps = int(float(budget))
        except ValueError:
            raise ConcordError(f"--budget {budget!r}: allowed values are {', '.join(BUDGETS)} or a number of "
                               "env steps per member") from None
        if steps <= 0:
            raise ConcordError(f"--budget {budget!r}: a number of env steps must be positive")
        params = {"total_steps": steps, "shaping_horizon": steps * 2 // 3,
                  "eval_every": max(1, steps // (PPOConfig.envs_per_member * PPOConfig.rollout * 12))}
    params.update(overrides)
    return PPOConfig(**params)


def mep_records(layout: str, members: int, budget: str = "quick", seed: int = 0, alpha: float = 0.01,
                progress=None):
    """Train an MEP population and return its zoo records: init / mid / final of each member."""
    from concordctl.zoo.play import Team, self_play
    from concordctl.zoo.store import PolicyRecord

    cfg = budget_config(budget, alpha=alpha if members > 1 else 0.0)
    actors, results, timing = train_population(layout, members, cfg, seed=seed, progress=progress)
    kind = "mep" if members > 1 else "sp"
    records = []
    for m, res in enumerate(results):
        for tag, cp in pick_checkpoints(res.checkpoints).items():
            net = MLPPolicy(actors[m].obs_shape, actors[m].hidden)
            from concordctl.zoo.policies import load_arrays

            load_arrays(net, cp.params)
            stats = self_play(layout, Team([net], ["lossless"]), 0, episodes=16, horizon=cfg.horizon,
                              seed=seed + 1000 + m).stats()
            stats["training_eval"] = {"sparse_return": cp.sparse_return, "std": cp.sparse_std}
            if tag == "final":  # ZSC-Eval reports the mean of the last five evaluations
                last = [c.sparse_return for c in res.checkpoints[-5:]]
                stats["training_eval"]["last5_mean"] = float(np.mean(last))
            records.append(PolicyRecord(
                id=f"{layout}/{kind}-{m}/{tag}", architecture=net.architecture(), encoding="lossless",
                params=cp.params, stats=stats,
                provenance={"kind": kind, "layout": layout, "seed": seed, "member": m, "population": members,
                            "checkpoint": tag, "training_steps": cp.step, "budget": budget,
                            "alpha": cfg.alpha, "ppo": cfg.to_dict(),
                            "curve": [{"step": c.step, "sparse_return": c.sparse_return} for c in res.checkpoints]}))
    return records, timing
