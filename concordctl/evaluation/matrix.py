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
from concordctl.learners.concord import Concord
from concordctl.learners.oracle import Oracle
from concordctl.learners.runfolder import read_config, read_state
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
    config = read_config(run_dir)
    spec = from_dict(config["stream"])
    read_state(run_dir, len(spec.tasks))  # a damaged state.json is refused here too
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


MAX_ENVS = 4096  # envs in one batched evaluation rollout (whole checkpoints are never split)


def _chunks(blocks: Sequence[int], size: int, cap: int = MAX_ENVS) -> list[list[int]]:
    """Consecutive runs of ``blocks`` (checkpoints of ``size`` envs each) of at most ``cap`` envs
    (a run holds at least one block)."""
    out: list[list[int]] = []
    for blk in blocks:
        if out and (len(out[-1]) + 1) * size <= cap:
            out[-1].append(blk)
        else:
            out.append([blk])
    return out


def _runs(keys: np.ndarray) -> list[tuple[int, int, int]]:
    """``(key, start, stop)`` for every run of equal consecutive ``keys``."""
    cut = np.flatnonzero(np.diff(keys)) + 1
    starts, stops = np.r_[0, cut], np.r_[cut, len(keys)]
    return [(int(keys[a]), int(a), int(b)) for a, b in zip(starts, stops)]


def _test_actors(learner, t: int, members: np.ndarray, z_hat: torch.Tensor | None
                 ) -> tuple[list[tuple[dict, int, int]], torch.Tensor | None]:
    """The actors checkpoint ``t``'s learner plays its test envs with (``(params, start, stop)``
    over envs whose players are ``members``) and its extra actor input (None when it has none)."""
    if isinstance(learner, Concord):
        return [(learner.params_for(z_hat[i]), a, b) for i, a, b in _runs(members)], None
    if isinstance(learner, Oracle):
        actor, extra = learner.test_actors(members)
        if actor is None:
            return [(learner.actor_params(), 0, len(members))], extra
        return [(learner.actor_params(k), a, b) for k, a, b in _runs(actor)], extra
    return [(learner.actor_params(t - 1), 0, len(members))], None


def _batched_rollout(driver, spec, team, blocks: list[tuple[list, torch.Tensor | None]], members: np.ndarray,
                     eps: float, seed: int, on_step=None):
    """One rollout of several checkpoints' envs side by side: ``blocks`` holds each checkpoint's
    ``(groups, extra)`` over ``len(members)`` envs; returns the batch and the episodes' returns in env order."""
    E = len(members)
    groups, extras = [], []
    for k, (g, extra) in enumerate(blocks):
        groups += [(p, k * E + a, k * E + b) for p, a, b in g]
        extras.append(extra)
    env = make_env(spec, team, E * len(blocks), seed)
    driver.gen.manual_seed(seed)
    extra = None if extras[0] is None else torch.cat(extras)
    batch, ep = driver.rollout(env, np.tile(members, len(blocks)), eps=eps, groups=groups, extra=extra,
                                on_step=on_step)
    order = np.argsort(ep["env_ids"])
    return env, batch, ep[env.metric][order]


@torch.no_grad()
def _evaluate(run_dir, config, spec, E, R, zero_shot, extra_ids, seed, progress, eps=0.0, skipped=()) -> dict:
    """Every checkpoint with every player: the checkpoints' envs play side by side in as few
    batched rollouts as ``MAX_ENVS`` allows (Concord first plays its recognition episodes the same
    way); each actor, generated or not, plays its own envs within the batch."""
    team, ids = _team(spec, extra_ids)
    N, X = len(spec.tasks), len(extra_ids)
    players = N + X
    probe = make_env(spec, team, 1, seed)
    info = env_info(probe)
    returns: list[list[list[float] | None]] = [[None] * N for _ in range(players)]
    missing, embeddings = [], None
    learners = {}
    for t in range(1, N + 1):
        if not (checkpoint_dir(run_dir, t) / "meta.json").exists():
            missing.append(t)
            continue
        learner = build_learner(config, info)
        load_checkpoint(run_dir, t, learner)
        learner.task = t - 1
        learners[t] = learner
    members = np.repeat(np.arange(players), E)
    present = sorted(learners)
    if zero_shot and present and isinstance(learners[present[0]], Concord):
        for i, t in enumerate(present):  # the actor changes at every step: one checkpoint at a time
            if progress:
                progress(i, len(present))
            learner = learners[t]
            learner.gen.manual_seed(seed + t)
            env = make_env(spec, team, members.size, seed + t)
            ep = _zero_shot_rollout(learner, env, members, t, eps)
            ret = ep[probe.metric][np.argsort(ep["env_ids"])]
            for p in range(players):
                returns[p][t - 1] = ret[members == p].tolist()
    elif present:
        z_hats: dict[int, torch.Tensor] = {}
        chunks = _chunks(present, members.size)
        is_concord = isinstance(learners[present[0]], Concord)
        n_calls, done = len(chunks) + (len(_chunks(present, R * players)) if is_concord else 0), 0
        T = spec.env.horizon

        def stepped(t: int) -> None:
            if progress and t % 10 == 9:
                progress(done * T + t + 1, n_calls * T)

        if is_concord:  # recognition episodes of every checkpoint, in batches
            rec_members = np.repeat(np.arange(players), R)
            for c, chunk in enumerate(_chunks(present, rec_members.size)):
                blocks = [([(learners[t].params_for(learners[t].embeddings[:t].mean(0)), 0, rec_members.size)], None)
                          for t in chunk]
                driver = learners[chunk[0]]
                env, batch, _ = _batched_rollout(driver, spec, team, blocks, rec_members,
                                                 driver.probe_epsilon(eps), seed + 1000 + c, stepped)
                S = rec_members.size
                for k, t in enumerate(chunk):
                    lr = learners[t]
                    preds = lr.recognise(env, batch.records[:, k * S:(k + 1) * S], batch.tm_actions[:, k * S:(k + 1) * S])
                    z_hat = preds.view(players, R, -1).mean(1)
                    if lr.told_identity:
                        z_hat[:N] = lr.embeddings[:N].detach()
                    z_hats[t] = z_hat
                    if t == N:
                        embeddings = {"teammates": ids, "learned": lr.embeddings[:N].detach().tolist(),
                                      "predicted": [{"teammate": int(p // R), "checkpoint": t, "episode": int(p % R),
                                                     "z": preds[p].tolist()} for p in range(preds.shape[0])]}
                done += 1
        for c, chunk in enumerate(chunks):
            blocks = [_test_actors(learners[t], t, members, z_hats.get(t)) for t in chunk]
            _, _, ret = _batched_rollout(learners[chunk[0]], spec, team, blocks, members, eps, seed + c, stepped)
            for k, t in enumerate(chunk):
                r = ret[k * members.size:(k + 1) * members.size]
                for p in range(players):
                    returns[p][t - 1] = r[members == p].tolist()
            done += 1
    if progress:
        progress(1, 1)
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
