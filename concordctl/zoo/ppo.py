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

import json
import time
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from concordctl.compact import nonzero_columns
from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.teammates.policies import MLPPolicy, to_arrays
from concordctl.threads import torch_threads


@dataclass
class PPOConfig:
    envs_per_member: int = 64
    rollout: int = 100  # steps per env between updates
    total_steps: int = 1_000_000  # env steps per member
    lr: float = 5e-4  # 1e-3 learns faster, but 1 MEP member of 8 locked into a shaped-reward loop
    # (soup pickups, never a delivery) early and stayed at 0 (docs/zoo.md)
    lr_anneal: bool = True  # decay the learning rate linearly to 0 over the run (steadier final policies)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 4
    minibatches: int = 8
    entropy_coef: float = 0.01  # the entropy bonus's weight, or its last value with a schedule
    # (fraction of the run, weight) points, linearly interpolated; empty: entropy_coef throughout
    entropy_schedule: tuple[tuple[float, float], ...] = ()
    value_coef: float = 0.1  # the critic shares the actor's trunk: at 0.5 its gradient dominates the
    # shared layers and self-play on coordination_ring learns 3-4x slower (docs/zoo.md)
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    shaping_horizon: int = 500_000  # env steps over which the shaped reward fades to 0
    alpha: float = 0.0  # MEP population-entropy bonus weight
    horizon: int = 400
    eval_every: int = 10  # updates between checkpoint evaluations
    eval_episodes: int = 8
    threads: int = 1  # torch threads while training (a small MLP gains nothing from more, and
    # several threads contend badly on a loaded 2-core machine)
    compact_inputs: bool = True  # the learner's first layer on the features a rollout uses (the same
    # numbers up to float order, ~1.7x faster learning on coordination_ring); false: the full product

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["entropy_schedule"] = [list(p) for p in self.entropy_schedule]
        return d

    def entropy_at(self, step: int) -> float:
        """The entropy bonus's weight after ``step`` env steps of this member."""
        if not self.entropy_schedule:
            return self.entropy_coef
        frac, coef = zip(*self.entropy_schedule)
        return float(np.interp(step / max(self.total_steps, 1), frac, coef))


class ValueHead(nn.Module):
    """The critic: a linear value on the actor's last hidden layer (actor and critic share the
    trunk, which halves the cost of learning; only the actor is stored in the zoo)."""

    def __init__(self, actor: MLPPolicy):
        super().__init__()
        self.actor = actor
        self.value = nn.Linear(actor.hidden[-1] if actor.hidden else int(np.prod(actor.obs_shape)), 1)

    def both(self, obs: torch.Tensor, cols: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits and values; with ``cols``, ``obs`` ``[n, len(cols)]`` holds only those features of
        the flattened observation, all others being zero (see :meth:`MLPPolicy.features`)."""
        h = self.actor.features(obs.reshape(obs.shape[0], -1), cols)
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
                     progress: Callable[[int, int, dict], None] | None = None,
                     hidden_rewards: list[dict] | None = None,
                     snapshot: str | Path | None = None) -> tuple[list[MLPPolicy], list[MemberResult], dict]:
    """Train ``members`` policies (self-play each, MEP bonus if ``config.alpha``); returns the final
    actors, per-member checkpoints (evaluated every ``eval_every`` updates, the first at step 0)
    and timing.  ``progress(done_steps, total_steps, info)`` is called after every update.

    With ``hidden_rewards`` (one HSP weight dict per pair, see :func:`sample_hidden_reward`) it trains
    HSP pairs instead: in pair k's envs chef 1 is a biased policy rewarded with
    ``sum_e w[e] * events_e + w["sparse"] * sparse`` and chef 2 a partner rewarded with the task
    reward; the actors come back as ``[biased_0, partner_0, biased_1, ...]``.

    With ``snapshot`` (a file path) the whole training state is written there after every checkpoint
    evaluation (atomically), and a run that finds a snapshot of the same layout, population, config,
    seed and hidden rewards continues from it, to the same weights and numbers as a run that was
    never interrupted.  A snapshot of other settings is ignored (and overwritten).  The caller
    removes the file once it has stored the results.
    """
    cfg = config
    with torch_threads(cfg.threads):
        return _train(layout, members, cfg, seed, progress, hidden_rewards, snapshot)


SNAPSHOT_VERSION = 1


def _snapshot_key(layout, members, cfg, seed, hidden_rewards) -> dict:
    return {"version": SNAPSHOT_VERSION, "layout": layout, "members": members, "config": cfg.to_dict(),
            "seed": seed, "hidden_rewards": hidden_rewards, "torch": torch.__version__}


def _write_snapshot(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """One ``.npz`` (no pickles), written atomically: the arrays, and the JSON ``meta`` as a byte array."""
    from concordctl.fileio import write_atomic

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object, so numpy adds no ".npz" to the temporary name
            np.savez(f, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)

    write_atomic(path, write)


def _read_snapshot(path: Path, key: dict) -> tuple[dict, dict[str, np.ndarray]] | None:
    """The snapshot at ``path`` if it was written for ``key``, else None (missing, unreadable or of
    other settings)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(f["__meta__"].tobytes().decode())
            if meta.get("key") != json.loads(json.dumps(key)):
                return None
            return meta, {k: f[k] for k in f.files if k != "__meta__"}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def _optimizer_arrays(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, np.ndarray], list]:
    sd = opt.state_dict()
    arrays = {f"{prefix}/{pid}/{k}": v.detach().cpu().numpy().copy()
              for pid, st in sd["state"].items() for k, v in st.items()}
    return arrays, sd["param_groups"]


def _load_optimizer(opt: torch.optim.Optimizer, prefix: str, arrays: dict[str, np.ndarray], groups: list) -> None:
    state: dict[int, dict] = {}
    for name, v in arrays.items():
        if name.startswith(prefix + "/"):
            pid, k = name[len(prefix) + 1:].split("/", 1)
            state.setdefault(int(pid), {})[k] = torch.from_numpy(v.copy())
    opt.load_state_dict({"state": state, "param_groups": groups})


def _train(layout, members, cfg, seed, progress, hidden_rewards=None, snapshot=None):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    pairs = hidden_rewards is not None
    E, T = cfg.envs_per_member, cfg.rollout
    blocks = len(hidden_rewards) if pairs else members  # env blocks of E envs each
    M = 2 * blocks if pairs else members  # agents
    if pairs and cfg.alpha > 0:
        raise ValueError("HSP pairs are trained without the MEP bonus")
    env = OvercookedVecEnv(layout, num_envs=E * blocks, horizon=cfg.horizon, seed=seed, obs="lossless")
    obs_shape = env.encode("lossless").shape[2:]
    actors = [MLPPolicy(obs_shape, cfg.hidden) for _ in range(M)]
    critics = [ValueHead(a) for a in actors]
    opts = [torch.optim.Adam(c.parameters(), lr=cfg.lr, eps=1e-5, fused=True) for c in critics]  # fused: 4x faster here
    results = [MemberResult() for _ in range(M)]
    updates = max(1, cfg.total_steps // (E * T))
    obs = env.reset()
    n = E if pairs else 2 * E  # samples per agent per step: one chef of each env of a pair, or both chefs

    def per_agent(x: np.ndarray) -> np.ndarray:
        """[blocks * E, 2, ...] per (env, chef) -> [M, n, ...] per agent (env-major, then chef)."""
        if not pairs:
            return x.reshape(M, E * 2, *x.shape[2:])
        y = x.reshape(blocks, E, 2, *x.shape[2:]).swapaxes(1, 2)  # agent 2k + c plays chef c of pair k
        return y.reshape(M, E, *x.shape[2:])

    def per_env(a: np.ndarray) -> np.ndarray:
        """The inverse of ``per_agent`` for actions: [M, n] -> [blocks * E, 2]."""
        if not pairs:
            return a.reshape(M * E, 2)
        return a.reshape(blocks, 2, E).swapaxes(1, 2).reshape(blocks * E, 2)

    if pairs:
        from concordctl.envs.overcooked.engine import HSP_EVENT_NAMES

        W = np.array([[w.get(e, 0.0) for e in HSP_EVENT_NAMES] for w in hidden_rewards], dtype=np.float32)
        w_sparse = np.array([w.get("sparse", 0.0) for w in hidden_rewards], dtype=np.float32)
        W_env = np.repeat(W, E, axis=0)  # [blocks * E, events]
    steps_done = 0
    ep_returns: list[list[float]] = [[] for _ in range(M)]
    t_rollout = t_learn = t_eval = 0.0

    def evaluate(member: int) -> tuple[float, float]:
        from concordctl.teammates.play import Team, self_play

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

    snap_path = Path(snapshot) if snapshot is not None else None
    key = _snapshot_key(layout, members, cfg, seed, hidden_rewards)
    start = 0

    def save_snapshot(next_update: int) -> None:
        arrays: dict[str, np.ndarray] = {}
        groups = []
        for m in range(M):
            for k, v in critics[m].state_dict().items():
                arrays[f"net/{m}/{k}"] = v.detach().cpu().numpy().copy()
            a, g = _optimizer_arrays(opts[m], f"opt/{m}")
            arrays.update(a)
            groups.append(g)
            for i, cp in enumerate(results[m].checkpoints):
                for k, v in cp.params.items():
                    arrays[f"cp/{m}/{i}/{k}"] = v
        env_arrays, env_extra = env.snapshot()
        arrays.update({f"env/{k}": v for k, v in env_arrays.items()})
        arrays["gen"] = gen.get_state().numpy()
        meta = {"key": key, "update": next_update, "steps_done": steps_done, "rng": rng.bit_generator.state,
                "env": env_extra, "optimizer_groups": groups, "ep_returns": [r[-E:] for r in ep_returns],
                "curves": [r.curve for r in results],
                "checkpoints": [[{"step": c.step, "sparse_return": c.sparse_return, "sparse_std": c.sparse_std}
                                 for c in r.checkpoints] for r in results],
                "timing": [t_rollout, t_learn, t_eval]}
        _write_snapshot(snap_path, meta, arrays)

    found = _read_snapshot(snap_path, key) if snap_path is not None else None
    if found is not None:
        meta, arrays = found
        for m in range(M):
            critics[m].load_state_dict({k[len(f"net/{m}/"):]: torch.from_numpy(v.copy()) for k, v in arrays.items()
                                        if k.startswith(f"net/{m}/")})
            _load_optimizer(opts[m], f"opt/{m}", arrays, meta["optimizer_groups"][m])
            results[m].curve = meta["curves"][m]
            results[m].checkpoints = [
                Checkpoint(c["step"], {k.split("/", 3)[3]: v for k, v in arrays.items()
                                       if k.startswith(f"cp/{m}/{i}/")}, c["sparse_return"], c["sparse_std"])
                for i, c in enumerate(meta["checkpoints"][m])]
        obs = env.restore({k[4:]: v for k, v in arrays.items() if k.startswith("env/")}, meta["env"])
        gen.set_state(torch.from_numpy(arrays["gen"].copy()))
        rng.bit_generator.state = meta["rng"]
        ep_returns = [list(r) for r in meta["ep_returns"]]
        steps_done, start = int(meta["steps_done"]), int(meta["update"])
        t_rollout, t_learn, t_eval = meta["timing"]
    else:
        checkpoint(0)
    for update in range(start, updates):
        frac = steps_done / max(cfg.shaping_horizon, 1)
        shaping = max(0.0, 1.0 - frac)
        ent_coef = cfg.entropy_at(steps_done)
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
                o = per_agent(obs)
                buf_obs[t] = o
                acts = np.empty((M, n), dtype=np.int64)
                for m in range(M):
                    x = _obs_tensor(o[m])
                    logits, value = critics[m].both(x)
                    p = torch.softmax(logits, -1)
                    a = torch.multinomial(p, 1, generator=gen).squeeze(-1)
                    acts[m] = a.numpy()
                    buf_logp[t, m] = torch.log(p.gather(1, a[:, None]).squeeze(1) + 1e-12).numpy()
                    buf_val[t, m] = value.numpy()
                buf_rew[t] = 0.0
                buf_act[t] = acts
                obs, reward, done, info = env.step(per_env(acts))
                team = per_agent(np.repeat(reward[:, None], 2, axis=1))
                buf_rew[t] += team + shaping * per_agent(info["shaped_reward_by_agent"])
                if pairs:  # the biased chefs get their hidden reward instead
                    hidden = per_agent((info["hsp_events"] * W_env[:, None, :]).sum(-1))
                    buf_rew[t, 0::2] = w_sparse[:, None] * team[0::2] + hidden[0::2]
                buf_done[t] = per_agent(np.repeat(done[:, None], 2, axis=1))
                if "episode" in info:
                    ids = info["episode"]["env_ids"]
                    for i, r in zip(ids, info["episode"]["sparse_return"]):
                        for agent in ((2 * (i // E), 2 * (i // E) + 1) if pairs else (i // E,)):
                            ep_returns[agent].append(float(r))
            o = per_agent(obs)
            for m in range(M):
                buf_val[T, m] = critics[m].both(_obs_tensor(o[m]))[1].numpy()
            if cfg.alpha > 0:  # the actors did not change during the rollout: the bonus of all its steps at once
                buf_rew += cfg.alpha * mep_bonus(actors, buf_obs, buf_act, np.exp(buf_logp))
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
            # the features that are zero in every sample of the rollout add nothing to the first
            # layer or its gradient: leave them out (three quarters of them on coordination_ring)
            flat = buf_obs[:, m].reshape(T * n, -1)
            if cfg.compact_inputs:
                cols = nonzero_columns(flat)
                X, C = torch.from_numpy(flat[:, cols].astype(np.float32)), torch.from_numpy(cols)
            else:
                X, C = torch.from_numpy(flat.astype(np.float32)), None
            A = torch.from_numpy(buf_act[:, m].reshape(-1))
            LP = torch.from_numpy(buf_logp[:, m].reshape(-1))
            ADV = torch.from_numpy(adv[:, m].reshape(-1))
            RET = torch.from_numpy(ret[:, m].reshape(-1))
            ADV = (ADV - ADV.mean()) / (ADV.std() + 1e-8)
            N = X.shape[0]
            mb = N // cfg.minibatches
            for _ in range(cfg.epochs):
                perm = torch.randperm(N, generator=gen)
                # shuffled once per epoch, so that each minibatch is a slice (one gather, not eight)
                Xs, As, LPs, ADVs, RETs = X[perm], A[perm], LP[perm], ADV[perm], RET[perm]
                for k in range(cfg.minibatches):
                    idx = slice(k * mb, (k + 1) * mb)
                    logits, v = critics[m].both(Xs[idx], C)
                    logp_all = torch.log_softmax(logits, -1)
                    logp = logp_all.gather(1, As[idx, None]).squeeze(1)
                    ratio = torch.exp(logp - LPs[idx])
                    a_ = ADVs[idx]
                    pg = -torch.min(ratio * a_, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * a_).mean()
                    ent = -(logp_all.exp() * logp_all).sum(-1).mean()
                    vloss = ((v - RETs[idx]) ** 2).mean()
                    loss = pg + cfg.value_coef * vloss - ent_coef * ent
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
            results[m].curve.append({"step": steps_done, "shaping": shaping, "entropy_coef": ent_coef, **info_m[m]})
        if (update + 1) % cfg.eval_every == 0 or update == updates - 1:
            checkpoint(steps_done)
            if snap_path is not None:
                save_snapshot(update + 1)
        if progress is not None:
            progress(steps_done, updates * E * T, {"train_return": [i["train_return"] for i in info_m]})
    timing = {"rollout_s": t_rollout, "learn_s": t_learn, "eval_s": t_eval,
              "env_steps": steps_done * blocks,
              "env_steps_per_s": steps_done * blocks / max(t_rollout + t_learn, 1e-9)}
    return actors, results, timing


def bench(layout: str = "coordination_ring", members: int = 1, updates: int = 10, repeats: int = 3,
          seed: int = 0) -> dict:
    """Self-play PPO throughput (env steps per second, rollout and learning, evaluations not
    counted) of the trainer as it runs (``compact_inputs``) and of the same trainer with the full
    first-layer product, ``repeats`` interleaved runs of ``updates`` updates each (the default
    budget's settings; MEP's bonus when ``members > 1``); the best run of each counts."""
    from concordctl.envs.overcooked.bench import best_of

    def runner(compact: bool) -> Callable[[], float]:
        cfg = budget_config("default", alpha=0.01 if members > 1 else 0.0, compact_inputs=compact,
                            eval_every=10**9, eval_episodes=1)
        cfg.total_steps = updates * cfg.envs_per_member * cfg.rollout

        def run() -> float:
            return train_population(layout, members, cfg, seed=seed)[2]["env_steps_per_s"]
        return run

    fast, full = best_of(runner(True), runner(False), repeats)
    return {"layout": layout, "members": members, "updates": updates,
            "env_steps_per_update": members * BUDGETS["default"]["envs_per_member"] * PPOConfig.rollout,
            "env_steps_per_s": fast, "reference_env_steps_per_s": full, "ratio": fast / full}


def mep_bonus(actors: list[MLPPolicy], obs: np.ndarray, acts: np.ndarray, own_prob: np.ndarray,
              chunk: int = 1600) -> np.ndarray:
    """MEP's population-entropy bonus ``-log pbar(a | s)`` of every sample of a rollout: ``obs``
    ``[T, M, n, ...]`` (member m's observations), ``acts`` ``[T, M, n]`` the actions taken and
    ``own_prob`` their probabilities under the member that took them (already known from acting);
    ``pbar`` is the mean over the ``M`` actors of the probability of the taken action.  The other
    members' probabilities are computed after the rollout, a member's samples in chunks of
    ``chunk`` rows per actor (a large batch costs about half as much per row as one env step's)."""
    T, M, n = acts.shape
    out = np.empty((T, M, n), dtype=np.float32)
    with torch.no_grad():
        for m in range(M):
            flat = obs[:, m].reshape(T * n, -1)
            cols = nonzero_columns(flat)  # the others are zero throughout (see MLPPolicy.features)
            X, C = flat[:, cols], torch.from_numpy(cols)
            A = torch.from_numpy(acts[:, m].reshape(-1))
            pbar = torch.from_numpy(own_prob[:, m].reshape(-1).astype(np.float32))
            for lo in range(0, T * n, chunk):
                x = _obs_tensor(X[lo:lo + chunk])
                a = A[lo:lo + chunk, None]
                for j in range(M):
                    if j != m:
                        pbar[lo:lo + chunk] += torch.softmax(actors[j].logits_on(x, C), -1).gather(1, a).squeeze(1)
            out[:, m] = (-torch.log(pbar / M + 1e-8)).numpy().reshape(T, n)
    return out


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
        from concordctl.learners.budget import MAX_STEPS, parse_steps

        try:
            steps = parse_steps(budget)  # an integer count (500000, 500k, 1.5M), never through a float
        except ValueError:
            raise ConcordError(f"--budget {budget!r}: allowed values are {', '.join(BUDGETS)} or a number of "
                               "env steps per member (500000, 500k, 1.5M)") from None
        if steps <= 0:
            raise ConcordError(f"--budget {budget!r}: a number of env steps must be positive")
        if steps > MAX_STEPS:
            raise ConcordError(f"--budget {budget!r}: at most {MAX_STEPS:,} env steps per member")
        params = {"total_steps": steps, "shaping_horizon": steps * 2 // 3,
                  "eval_every": max(1, steps // (PPOConfig.envs_per_member * PPOConfig.rollout * 12))}
    params.update(overrides)
    return PPOConfig(**params)


def _checkpoint_records(layout: str, actor: MLPPolicy, res: MemberResult, cfg: PPOConfig, entry: str,
                        provenance: dict, eval_seed: int, extra_stats: dict | None = None) -> list:
    """The zoo records of one trained policy: its init / mid / final checkpoints (``entry/<tag>``),
    each with 16 sampled self-play episodes, its training evaluation and the training curve."""
    from concordctl.teammates.play import Team, self_play
    from concordctl.teammates.policies import load_arrays
    from concordctl.teammates.store import PolicyRecord

    records = []
    for tag, cp in pick_checkpoints(res.checkpoints).items():
        net = load_arrays(MLPPolicy(actor.obs_shape, actor.hidden), cp.params)
        stats = self_play(layout, Team([net], ["lossless"]), 0, episodes=16, horizon=cfg.horizon,
                          seed=eval_seed).stats()
        stats["training_eval"] = {"sparse_return": cp.sparse_return, "std": cp.sparse_std}
        if tag == "final":  # ZSC-Eval reports the mean of the last five evaluations
            stats["training_eval"]["last5_mean"] = float(np.mean([c.sparse_return for c in res.checkpoints[-5:]]))
        stats.update(extra_stats or {})
        records.append(PolicyRecord(
            id=f"{entry}/{tag}", architecture=net.architecture(), encoding="lossless", params=cp.params, stats=stats,
            provenance={**provenance, "layout": layout, "checkpoint": tag, "training_steps": cp.step,
                        "ppo": cfg.to_dict(),
                        "curve": [{"step": c.step, "sparse_return": c.sparse_return} for c in res.checkpoints]}))
    return records


def mep_records(layout: str, members: int, budget: str = "quick", seed: int = 0, alpha: float = 0.01,
                progress=None, snapshot: str | Path | None = None):
    """Train an MEP population and return its zoo records: init / mid / final of each member
    (``snapshot``: see :func:`train_population`)."""
    cfg = budget_config(budget, alpha=alpha if members > 1 else 0.0)
    actors, results, timing = train_population(layout, members, cfg, seed=seed, progress=progress,
                                               snapshot=snapshot)
    kind = "mep" if members > 1 else "sp"
    records = []
    for m, res in enumerate(results):
        records += _checkpoint_records(layout, actors[m], res, cfg, f"{layout}/{kind}-{m}",
                                       {"kind": kind, "seed": seed, "member": m, "population": members,
                                        "budget": budget, "alpha": cfg.alpha}, seed + 1000 + m)
    return records, timing


# HSP hidden-reward weights for the old-format layouts (FACTS 2: random1 / unident_s); used for every layout
HSP_WEIGHT_CHOICES = {
    "pickup_onion_from_O": (-10.0, 0.0, 10.0),
    "pickup_dish_from_D": (0.0, 10.0),
    "SOUP_PICKUP": (-10.0, 0.0, 10.0),
    "PLACEMENT_IN_POT": (-10.0, 0.0, 10.0),
    "delivery": (-10.0, 0.0),
    "sparse": (0.0, 1.0),
}


def sample_hidden_reward(rng: np.random.Generator) -> dict[str, float]:
    """One HSP biased policy's hidden-reward weights: each drawn from its FACTS 2 choices (others 0)."""
    return {k: float(rng.choice(v)) for k, v in HSP_WEIGHT_CHOICES.items()}


def select_diverse(profiles: np.ndarray, k: int) -> list[int]:
    """HSP's greedy selection: normalise each event by its maximum over the candidates, start from
    the candidate farthest (summed L1) from all others, then repeatedly add the candidate with the
    largest summed L1 distance to those chosen."""
    p = np.asarray(profiles, dtype=float)
    scale = np.abs(p).max(0)
    p = p / np.where(scale > 0, scale, 1.0)
    d = np.abs(p[:, None, :] - p[None, :, :]).sum(-1)
    chosen = [int(d.sum(1).argmax())]
    while len(chosen) < min(k, len(p)):
        score = d[:, chosen].sum(1)
        score[chosen] = -np.inf
        chosen.append(int(score.argmax()))
    return chosen


def hsp_records(layout: str, keep: int, candidates: int | None = None, budget: str = "quick", seed: int = 0,
                progress=None, snapshot: str | Path | None = None):
    """Train ``candidates`` HSP pairs (default 2 x ``keep``), each with hidden-reward weights drawn for
    its seed, keep the ``keep`` biased policies whose event profiles (with their partner) are most
    diverse, and return their zoo records (init / mid / final)."""
    from concordctl.envs.overcooked.engine import HSP_EVENT_NAMES, HSP_OLD_EVENT_NAMES
    from concordctl.teammates.play import Team, play

    candidates = candidates or 2 * keep
    rng = np.random.default_rng(seed)
    weights = [sample_hidden_reward(rng) for _ in range(candidates)]
    cfg = budget_config(budget, alpha=0.0)
    actors, results, timing = train_population(layout, 0, cfg, seed=seed, progress=progress, hidden_rewards=weights,
                                               snapshot=snapshot)
    # event profile of each biased policy playing with its partner (HSP's old-format events)
    team = Team(actors, ["lossless"] * len(actors))
    eps = 8
    res = play(layout, team, np.repeat(np.arange(0, 2 * candidates, 2), eps), team,
               np.repeat(np.arange(1, 2 * candidates, 2), eps), horizon=cfg.horizon, seed=seed + 7)
    cols = [HSP_EVENT_NAMES.index(e) for e in HSP_OLD_EVENT_NAMES]
    profiles = res.hsp_event_counts[:, 0, cols].reshape(candidates, eps, len(cols)).mean(1)
    chosen = select_diverse(profiles, keep)
    records = []
    for rank, c in enumerate(chosen):
        records += _checkpoint_records(
            layout, actors[2 * c], results[2 * c], cfg, f"{layout}/hsp-{rank}",
            {"kind": "hsp", "seed": seed, "candidate": c, "candidates": candidates, "budget": budget,
             "hidden_reward_weights": weights[c]}, seed + 1000 + rank,
            {"event_profile_with_partner": dict(zip(HSP_OLD_EVENT_NAMES, profiles[c].tolist()))})
    return records, timing
