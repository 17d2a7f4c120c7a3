"""Human-like combat teammates: DOP teams trained on a map, kept at three skill levels.

As the paper does (sec. 4.2), one DOP team (the learners' Vanilla core with every ally unit an AI
agent) is trained on the map against the scripted enemy; it is evaluated every ``eval_every``
env steps, and three of these snapshots become the poor, medium and expert (P, M, E) teammates:

* expert: the snapshot with the highest evaluated win rate (the latest of equals);
* poor and medium: among the snapshots before it, the ones whose win rates are nearest to
  ``targets`` (by default a fifth and a half of the expert's), the poor one before the medium one.

Each chosen snapshot is evaluated again on fresh episodes and stored with its measured win rate.
A stored teammate is the team's whole GRU actor (class ``dop-gru``); in a stream it plays the unit
it held in the team (see :mod:`concordctl.learners.combat_team`).  Teammates sample their actions
from their policy, as do the zoo's Overcooked teammates.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
import torch

from concordctl.envs.combat.maps import get_map
from concordctl.learners.vanilla import Vanilla
from concordctl.learners.combat_team import CombatTeam, CombatTeamEnv
from concordctl.threads import torch_threads
from concordctl.learners.config import LearnerConfig
from concordctl.learners.core import EpisodeBuffer, epsilon_at
from concordctl.learners.teamenv import env_info
from concordctl.teammates.policies import RecurrentActorPolicy
from concordctl.teammates.store import PolicyRecord

LEVELS = ("poor", "medium", "expert")
# DOP on these maps: the paper's Table 1 with the learning-speed settings of the quick start (the
# SMAC reward is already scaled to at most 20 per battle, so it is not scaled down again)
TEAM_LEARNER = {"reward_scale": 1.0, "lr_critic": 1e-3, "td_lambda": 0.95, "epsilon_steps": 200_000,
                "actor_chunk": 120}
DEFAULT_STEPS = {"3m": 2_000_000, "4m": 2_000_000, "2s1z": 2_000_000, "2z1s": 2_000_000}


def _actor_arrays(learner: Vanilla) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in learner.actor.params().items()}


def _policy_net(map_name: str, arrays: dict[str, np.ndarray], hidden: int) -> RecurrentActorPolicy:
    probe = CombatTeamEnv(map_name, 1, get_map(map_name).episode_limit, None,
                          ai_units=range(get_map(map_name).n_allies))
    net = RecurrentActorPolicy(probe.obs_dim, probe.n_actions, probe.n_ai, hidden)
    net.load_state_dict({k: torch.from_numpy(v) for k, v in arrays.items()})
    return net.eval()


@torch.no_grad()
def team_win_rate(map_name: str, arrays: dict[str, np.ndarray], hidden: int, episodes: int, seed: int) -> dict:
    """Win rate and return of the team whose actor is ``arrays`` playing every ally unit (sampled
    actions), over ``episodes`` battles."""
    m = get_map(map_name)
    net = _policy_net(map_name, arrays, hidden)
    # every unit a "teammate" played by the stored policy, no AI agent: exactly how streams use it
    team = CombatTeam([[net] * m.n_allies], [["team"] * m.n_allies])
    env = CombatTeamEnv(map_name, episodes, m.episode_limit, team, seed=seed, ai_units=[])
    env.reset(np.zeros(episodes, dtype=np.int64))
    info: dict = {}
    for _ in range(env.horizon):
        env.record()
        _, _, _, done, info = env.step(np.zeros((episodes, 0), dtype=np.int64))
        if done.all():
            break
    ep = info["episode"]
    return {"win_rate": float(np.mean(ep["win_rate"])), "episodes": int(episodes),
            "return_mean": float(np.mean(ep["sparse_return"])), "return_std": float(np.std(ep["sparse_return"])),
            "length_mean": float(np.mean(ep["length"]))}


def choose_levels(history: list[dict], targets: tuple[float, float] = (0.2, 0.5)) -> dict[str, int]:
    """Indices into ``history`` (snapshots in training order, the untrained one first, each with
    ``win_rate``) of the poor, medium and expert snapshots: trained snapshots, in training order."""
    if len(history) < 4:
        raise ValueError("need at least four evaluated snapshots (the untrained one and three trained)")
    wins = np.array([h["win_rate"] for h in history])
    e = max(int(np.flatnonzero(wins == wins.max())[-1]), 3)  # leave room for the two before it
    best = wins[e]
    m = 2 + int(np.argmin(np.abs(wins[2:e] - targets[1] * best)))
    p = 1 + int(np.argmin(np.abs(wins[1:m] - targets[0] * best)))
    return {"poor": p, "medium": m, "expert": e}


ProgressFn = Callable[[int, int, dict], None]


def train_team(map_name: str, steps: int, seed: int = 0, eval_every: int = 50_000, eval_episodes: int = 64,
               overrides: dict[str, Any] | None = None, progress: ProgressFn | None = None) -> dict:
    """Train one DOP team on ``map_name`` for ``steps`` env steps; returns the evaluated snapshots
    (``history``: steps, win rate, actor arrays), the learner configuration and timing."""
    m = get_map(map_name)
    cfg = LearnerConfig.from_overrides({**TEAM_LEARNER, **(overrides or {})}, "team learner").resolved()
    with torch_threads(cfg.threads):
        B, T = cfg.batch_episodes * cfg.rollout_batches, m.episode_limit
        units = list(range(m.n_allies))
        env = CombatTeamEnv(m.name, B, T, None, seed=seed, ai_units=units)
        learner = Vanilla(cfg, env_info(env), 1, seed)
        learner.before_task(0)
        buffer = EpisodeBuffer(cfg.buffer_episodes, T, env.record_shape, env.code_dtype, env.n_ai, 0)
        history: list[dict] = []

        def evaluate(done_steps: int) -> None:
            arrays = _actor_arrays(learner)
            stats = team_win_rate(m.name, arrays, cfg.actor_hidden, eval_episodes, seed * 7919 + len(history))
            history.append({"steps": done_steps, **stats, "arrays": arrays})

        evaluate(0)
        n, next_eval, t0 = 0, eval_every, time.perf_counter()
        members = np.zeros(B, dtype=np.int64)
        while n < steps:
            eps = epsilon_at(cfg, n)
            batch, ep = learner.rollout(env, members, eps)
            for part in np.array_split(np.arange(B), cfg.rollout_batches):
                sub = batch.take(part)
                buffer.add(sub)
                learner.learn(env, sub, buffer, eps)
            n += int(ep["length"].sum())
            if n >= next_eval or n >= steps:
                evaluate(n)
                next_eval += eval_every
            if progress:
                progress(min(n, steps), steps, {"train_win_rate": float(np.mean(ep["win_rate"])),
                                                "eval_win_rate": history[-1]["win_rate"]})
        seconds = time.perf_counter() - t0
    return {"history": history, "config": cfg.to_dict(), "env_steps": n, "seconds": seconds}


def team_records(map_name: str, steps: int, seed: int = 0, eval_every: int = 50_000, eval_episodes: int = 64,
                 final_episodes: int = 256, overrides: dict[str, Any] | None = None,
                 progress: ProgressFn | None = None) -> tuple[list[PolicyRecord], dict]:
    """Train a team and return its poor / medium / expert zoo records (and the training summary)."""
    m = get_map(map_name)
    out = train_team(m.name, steps, seed, eval_every, eval_episodes, overrides, progress)
    hist = out["history"]
    levels = choose_levels(hist)
    cfg = out["config"]
    records = []
    for level in LEVELS:
        h = hist[levels[level]]
        stats = team_win_rate(m.name, h["arrays"], cfg["actor_hidden"], final_episodes, 10_007 + seed)
        net = _policy_net(m.name, h["arrays"], cfg["actor_hidden"])
        records.append(PolicyRecord(
            id=f"{m.name}/dop-{seed}/{level}", architecture=net.architecture(), encoding="smac",
            params={k: v.copy() for k, v in h["arrays"].items()},
            provenance={"kind": "dop", "layout": m.name, "checkpoint": level, "seed": seed, "budget": str(steps),
                        "training_steps": int(h["steps"]), "team_steps": int(out["env_steps"]),
                        "trainer": "concordctl DOP (Vanilla core, every ally an AI agent)",
                        "learner": cfg, "eval_every": eval_every,
                        "selection_win_rate": h["win_rate"], "selection_episodes": h["episodes"]},
            stats={"win_rate": stats["win_rate"], "episodes": stats["episodes"],
                   "sparse_return": {"mean": stats["return_mean"], "std": stats["return_std"]},
                   "length_mean": stats["length_mean"]}))
    summary = {"env_steps": out["env_steps"], "seconds": out["seconds"],
               "env_steps_per_s": out["env_steps"] / max(out["seconds"], 1e-9),
               "history": [{k: v for k, v in h.items() if k != "arrays"} for h in hist], "levels": levels}
    return records, summary
