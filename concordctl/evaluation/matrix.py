"""P_i(t): the return with teammate i of the agent saved after training on teammate t.

Every teammate (the stream's, and any others from the zoo) plays its test episodes in one batch
per checkpoint.  How the agent knows whom it plays with depends on the learner:

* Vanilla, EWC, CLEAR: one actor for everyone, nothing to know;
* Oracle: told the teammate (its one-hot input, or with an actor per teammate that teammate's actor);
  a teammate outside the stream gets the mean one-hot, or the stream teammates' actors in turn;
* Concord (ID): told the teammate (its learned embedding); outside the stream it recognises, as Concord;
* Concord: plays ``recognition_episodes`` with each teammate first, with the actor of the mean of the
  embeddings learned so far (or at random, with ``recognition_probe: random``); the recogniser's
  last-step prediction from each episode, averaged, generates the actor for the test episodes.  With
  ``zero_shot`` it recognises within the test episode instead: after every step the recogniser's
  running prediction generates the next action's actor.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from concordctl.errors import ConcordError
from concordctl.evaluation.metrics import all_metrics
from concordctl.fileio import write_text
from concordctl.learners.algos import Concord, Oracle
from concordctl.learners.run import (build_learner, checkpoint_dir, env_info, load_checkpoint, make_env, read_json,
                                     write_json)
from concordctl.streams import from_dict
from concordctl.zoo.play import Team
from concordctl.zoo.store import Zoo

FORMAT = "concordctl-eval-matrix"


def _team(spec, extra_ids: Sequence[str]):
    if spec.env.family == "combat":
        return _combat_team(spec, extra_ids)
    ids = [t.ids[0] for t in spec.tasks] + list(extra_ids)
    with Zoo(spec.zoo) as zoo:
        recs = []
        for i in ids:
            if i not in zoo:
                raise ConcordError(f"{spec.zoo}: no policy {i!r} (teammates outside the stream must be zoo policies)")
            rec = zoo.policy(i)
            if i in extra_ids and rec.layout != spec.env.layout:
                raise ConcordError(f"{spec.zoo}: {i!r} plays {rec.layout!r}, the stream plays {spec.env.layout!r}")
            recs.append(rec)
    return Team.from_records(recs), ids


def _combat_team(spec, extra: Sequence[str]):
    """Combat teammates: each task's tuple of policies; an extra teammate is a ``+``-joined tuple of
    zoo ids, one per teammate unit (``4m/dop-0/poor+4m/dop-0/expert``)."""
    from concordctl.learners.combat_team import CombatTeam

    groups = [list(t.ids) for t in spec.tasks] + [x.split("+") for x in extra]
    with Zoo(spec.zoo) as zoo:
        recs = []
        for g in groups:
            for i in g:
                if i not in zoo:
                    raise ConcordError(f"{spec.zoo}: no policy {i!r} (teammates outside the stream must be zoo policies)")
            recs.append([zoo.policy(i) for i in g])
    team = CombatTeam.from_records(recs, spec.env.layout, f"stream {spec.name!r}")
    return team, ["+".join(g) for g in groups]


@torch.no_grad()
def _recognise(learner: Concord, spec, team: Team, n_players: int, rec_eps: int, t: int, seed: int,
               eps: float = 0.0):
    """Recognition episodes with every player; returns the mean prediction per player ``[P, emb]`` and
    every episode's prediction ``[P * rec_eps, emb]``."""
    members = np.repeat(np.arange(n_players), rec_eps)
    env = make_env(spec, team, members.size, seed)
    prior = learner.embeddings[:t].mean(0)
    batch, _ = learner.rollout(env, members, eps=learner.probe_epsilon(eps), params=learner.params_for(prior))
    preds = learner.recognise(env, batch.records, batch.tm_actions)
    per = preds.view(n_players, rec_eps, -1)
    return per.mean(1), preds


@torch.no_grad()
def _zero_shot_rollout(learner: Concord, env, members: np.ndarray, t: int, eps: float = 0.0):
    """Test episodes in which the recogniser's running prediction picks the actor at every step."""
    from concordctl.learners.core import mixed_probs
    from concordctl.learners.nets import actor_step

    B, T, n = env.num_envs, env.horizon, learner.n_ai
    env.reset(members)
    rec = learner.recogniser
    rec.eval()
    z = learner.embeddings[:t].mean(0).expand(B, -1)
    h = torch.zeros(B * n, learner.cfg.actor_hidden)
    hr = torch.zeros(1, B, rec.gru.hidden_size)
    prev = torch.full((B, n), -1, dtype=torch.long)
    info = {}
    for step in range(T):
        record = env.record()
        obs, _ = env.decode(record, step)
        params = learner.params_for(z)
        if n > 1:
            params = {k: v.repeat_interleave(n, 0) for k, v in params.items()}
        logits, h = actor_step(params, learner.actor_inputs(obs[:, :n], prev, None), h)
        avail = env.masks(record)[1]
        probs = mixed_probs(logits, eps, None if avail is None else avail.reshape(B * n, -1))
        a = torch.multinomial(probs, 1, generator=learner.gen).squeeze(-1)
        tm, _, _, done, info = env.step(a.view(B, n).numpy())
        x = learner.recogniser_inputs(env, record, tm, timestep=step)
        y, hr = rec.gru(torch.relu(rec.fc(x)).unsqueeze(0), hr)
        z = rec.out(y[0])
        prev = a.view(B, n)
        if done.all():
            break
    return info.get("episode", {})


def evaluate_run(run_dir: Path, episodes: int | None = None, recognition_episodes: int | None = None,
                 zero_shot: bool = False, extra_ids: Sequence[str] = (), seed: int = 12345,
                 progress: Callable[[int, int], None] | None = None, epsilon: float | None = None) -> dict:
    """Compute the matrix of a run folder; writes ``eval/matrix.json``, ``eval/matrix.csv`` and, for
    Concord, ``eval/embeddings.json``; returns the matrix record."""
    run_dir = Path(run_dir)
    config = read_json(run_dir / "config.json")
    spec = from_dict(config["stream"])
    E = int(episodes if episodes is not None else spec.eval.test_episodes)
    R = int(recognition_episodes if recognition_episodes is not None else spec.eval.recognition_episodes)
    if E <= 0 or R <= 0:
        raise ConcordError(f"--episodes and --recognition-episodes must be positive, got {E} and {R}")
    eps = float(epsilon if epsilon is not None else spec.eval.epsilon)
    if not 0 <= eps <= 1:
        raise ConcordError(f"--epsilon must be from 0 to 1, got {eps}")
    extra_ids, skipped = _with_spec_extras(spec, list(extra_ids))
    threads_before = torch.get_num_threads()
    torch.set_num_threads(max(1, int(config["learner"].get("threads", 1))))
    try:
        return _evaluate(run_dir, config, spec, E, R, zero_shot, extra_ids, seed, progress, eps, skipped)
    finally:
        torch.set_num_threads(threads_before)


def _with_spec_extras(spec, extra_ids: list[str]) -> tuple[list[str], list[str]]:
    """``--extra`` ids, then the spec's ``eval.extra`` ones (:func:`extra_teammates`); the default
    ``[human]`` rows the zoo cannot give are left out and returned as skipped."""
    from concordctl.streams.spec import extra_teammates

    wanted, required = extra_teammates(spec)
    wanted = [i for i in wanted if i not in extra_ids]
    if not wanted or not Path(spec.zoo).exists():
        return extra_ids + (wanted if required else []), ([] if required else wanted)
    with Zoo(spec.zoo) as zoo:
        have = [i for i in wanted if i in zoo]
    if required:
        missing = [i for i in wanted if i not in have]
        if missing:
            raise ConcordError(f"{spec.zoo}: no policy {missing[0]!r}, which the stream's eval.extra names "
                               f"(build it with `concordctl zoo build --layout {spec.env.layout} --bc-human`)")
    return extra_ids + have, [i for i in wanted if i not in have]


def _evaluate(run_dir, config, spec, E, R, zero_shot, extra_ids, seed, progress, eps=0.0, skipped=()) -> dict:
    team, ids = _team(spec, extra_ids)
    N, X = len(spec.tasks), len(extra_ids)
    players = N + X
    probe = make_env(spec, team, 1, seed)
    info = env_info(probe)
    returns: list[list[list[float] | None]] = [[None] * N for _ in range(players)]
    missing, embeddings = [], None
    for t in range(1, N + 1):
        if progress:
            progress(t - 1, N)
        if not (checkpoint_dir(run_dir, t) / "meta.json").exists():
            missing.append(t)
            continue
        learner = build_learner(config, info)
        load_checkpoint(run_dir, t, learner)
        learner.task = t - 1
        learner.gen.manual_seed(seed + t)
        members = np.repeat(np.arange(players), E)
        env = make_env(spec, team, members.size, seed + t)
        if isinstance(learner, Concord) and zero_shot:
            ep = _zero_shot_rollout(learner, env, members, t, eps)
        else:
            params, extra = None, None
            if isinstance(learner, Concord):
                z_hat, preds = _recognise(learner, spec, team, players, R, t, seed + 1000 + t, eps)
                if learner.told_identity:
                    z_hat[:N] = learner.embeddings[:N].detach()
                params = learner.params_for(z_hat[torch.from_numpy(members)])
                if t == N:
                    embeddings = {"teammates": ids, "learned": learner.embeddings[:N].detach().tolist(),
                                  "predicted": [{"teammate": int(p // R), "checkpoint": t, "episode": int(p % R),
                                                 "z": preds[p].tolist()} for p in range(preds.shape[0])]}
            elif isinstance(learner, Oracle):
                params, extra = learner.test_inputs(members)
            _, ep = learner.rollout(env, members, eps=eps, params=params, extra=extra)
        order = np.argsort(ep["env_ids"])
        ret = ep[probe.metric][order]
        for i in range(players):
            returns[i][t - 1] = ret[members == i].tolist()
    if progress:
        progress(N, N)
    P = [[None if r is None else float(np.mean(r)) for r in row] for row in returns]
    stream_P = np.array([[np.nan if v is None else v for v in row] for row in P[:N]], dtype=float)
    complete = not missing
    metrics = all_metrics(stream_P) if complete else {"average": None, "forgetting": None, "forward_transfer": None}
    result = {
        "format": FORMAT, "version": 1, "run": run_dir.name, "stream": spec.name, "algo": config.get("label", config["algo"]),
        "seed": config["seed"], "metric": probe.metric, "teammates": [t.label for t in spec.tasks],
        "teammate_ids": ids[:N], "checkpoints": list(range(1, N + 1)),
        "P": P[:N], "episodes": returns[:N], "complete": complete, "missing_checkpoints": missing,
        "metrics": metrics,
        "settings": {"episodes": E, "recognition_episodes": R, "zero_shot": zero_shot, "seed": seed, "epsilon": eps},
    }
    if X:
        result["extra"] = {"teammates": list(extra_ids), "P": P[N:], "episodes": returns[N:]}
    if skipped:  # the default eval.extra rows the zoo does not hold
        result["extra_skipped"] = list(skipped)
    out = run_dir / "eval"
    out.mkdir(exist_ok=True)
    write_json(out / "matrix.json", result)
    _write_csv(out / "matrix.csv", result)
    if embeddings is not None:
        write_json(out / "embeddings.json", embeddings)
    return result


def _write_csv(path: Path, result: dict) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    N = len(result["teammates"])
    w.writerow(["teammate"] + [f"after_{t}" for t in range(1, N + 1)])
    rows = list(zip(result["teammates"], result["P"]))
    if "extra" in result:
        rows += list(zip(result["extra"]["teammates"], result["extra"]["P"]))
    for name, row in rows:
        w.writerow([name] + ["" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f}" for v in row])
    write_text(path, buf.getvalue())
