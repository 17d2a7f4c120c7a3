"""P_i(t): the return with teammate i of the agent saved after training on teammate t.

Every teammate (the stream's, and any others from the zoo) plays its test episodes in one batch
per checkpoint.  How the agent knows whom it plays with is the learner's own (its test hooks in
:class:`concordctl.learners.core.Learner`, described in docs/learners.md "The learner contract"):

* ``test_probe``: episodes it plays with each teammate first (Concord's recognition episodes,
  ``recognition_episodes`` of them, ``recognition_draws`` times: by default once before every test
  episode, so a cell averages over recognitions as over games), batched over checkpoints as the
  test episodes are;
* ``test_policy``: the actors (and extra actor input) its test envs are played with, from those
  episodes (Vanilla, EWC, CLEAR: one actor; Oracle: told the teammate; Concord: the actor generated
  from the recognised embedding), and records to keep beside the matrix (Concord's embeddings);
* ``test_rollout``: with ``zero_shot``, a learner that ``adapts_in_episode`` plays the test
  episodes itself (Concord recognises within the episode), one checkpoint at a time.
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
from concordctl.learners.core import Probe, TestPolicy
from concordctl.runs.runfolder import eval_dir, read_config, read_state
from concordctl.runs.run import build_learner, checkpoint_dir, env_info, load_checkpoint, make_env, write_json
from concordctl.streams import from_dict
from concordctl.teammates.store import Zoo
from concordctl.threads import torch_threads
from concordctl.zoo.families import get_family

FORMAT = "concordctl-eval-matrix"


def _team(spec, extra_ids: Sequence[str]):
    """The matrix's teammates (the stream's, then ``extra_ids``) and its rows' ids, from the stream's
    family (:meth:`concordctl.zoo.families.EnvFamily.eval_team`; combat: an extra teammate is a
    ``+``-joined tuple of zoo ids, one per teammate unit)."""
    return get_family(spec.env.family).eval_team(spec, extra_ids)


def as_choices(algo: str) -> list[str]:
    """The learners a run of ``algo`` can be evaluated as (``eval matrix --as``): those whose
    training is ``algo``'s step for step (``Learner.trains_as``)."""
    from concordctl.learners.registry import LEARNERS

    return [name for name, cls in LEARNERS.items() if cls.trains_as == algo]


def config_as(run_dir: Path, config: dict, as_algo: str | None) -> dict:
    """The run's configuration evaluated as ``as_algo`` (None: as trained); ConcordError naming the
    run's config.json and the allowed learners when its checkpoints cannot be evaluated so."""
    if as_algo is None or as_algo == config["algo"]:
        return config
    allowed = as_choices(config["algo"])
    if as_algo not in allowed:
        raise ConcordError(f"--as {as_algo!r}: {Path(run_dir) / 'config.json'} holds a {config['algo']!r} run, "
                           f"whose checkpoints are evaluated as: {', '.join([config['algo']] + allowed)}")
    label = config.get("label", config["algo"])
    return {**config, "algo": as_algo, "label": as_algo if label == config["algo"] else f"{label}-as-{as_algo}",
            "trained_as": config["algo"]}


def evaluate_run(run_dir: Path, episodes: int | None = None, recognition_episodes: int | None = None,
                 zero_shot: bool = False, extra_ids: Sequence[str] = (), seed: int = 12345,
                 progress: Callable[[int, int], None] | None = None, epsilon: float | None = None,
                 as_algo: str | None = None, recognition_draws: int | None = None) -> dict:
    """Compute the matrix of a run folder; writes ``eval/matrix.json``, ``eval/matrix.csv`` and the
    records the learner's test policy keeps (Concord: ``eval/embeddings.json``); returns the matrix record.
    With ``as_algo`` the checkpoints are evaluated as that learner (:func:`as_choices`: Concord's as
    Concord (ID)), written to ``eval/as-<as_algo>/`` beside the run's own evaluation.
    ``recognition_draws`` (default: the spec's ``eval.recognition_draws``, else one per test
    episode) must divide the test episodes."""
    run_dir = Path(run_dir)
    config = config_as(run_dir, read_config(run_dir), as_algo)
    spec = from_dict(config["stream"])
    read_state(run_dir, len(spec.tasks))  # a damaged state.json is refused here too
    E = int(episodes if episodes is not None else spec.eval.test_episodes)
    R = int(recognition_episodes if recognition_episodes is not None else spec.eval.recognition_episodes)
    if E <= 0 or R <= 0:
        raise ConcordError(f"--episodes and --recognition-episodes must be positive, got {E} and {R}")
    D = recognition_draws if recognition_draws is not None else spec.eval.recognition_draws
    D = E if D is None else int(D)
    if D <= 0 or E % D:
        raise ConcordError(f"--recognition-draws must divide the {E} test episodes, got {D}; allowed: "
                           + ", ".join(str(d) for d in range(1, E + 1) if E % d == 0))
    eps = float(epsilon if epsilon is not None else spec.eval.epsilon)
    if not 0 <= eps <= 1:
        raise ConcordError(f"--epsilon must be from 0 to 1, got {eps}")
    extra_ids, skipped = _with_spec_extras(spec, list(extra_ids))
    with torch_threads(max(1, int(config["learner"].get("threads", 1)))):
        return _evaluate(run_dir, config, spec, E, R, D, zero_shot, extra_ids, seed, progress, eps, skipped,
                         eval_dir(run_dir, config["algo"] if "trained_as" in config else None))


def _with_spec_extras(spec, extra_ids: list[str]) -> tuple[list[str], list[str]]:
    """``--extra`` ids, then the spec's ``eval.extra`` ones (:func:`extra_teammates`); the default
    ``[human]`` rows the zoo cannot give are left out and returned as skipped."""
    from concordctl.streams.spec import extra_teammates
    from concordctl.zoo.families import get_family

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
                               f"(build it with `{get_family(spec.env.family).human_proxy_hint(spec)}`)")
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


def _batched_rollout(driver, spec, team, blocks: list[TestPolicy], members: np.ndarray, eps: float, seed: int,
                     on_step=None):
    """One rollout of several checkpoints' envs side by side: ``blocks`` holds each checkpoint's
    test policy over ``len(members)`` envs; returns the batch and the episodes' returns in env order."""
    E = len(members)
    groups, extras = [], []
    for k, policy in enumerate(blocks):
        groups += [(p, k * E + a, k * E + b) for p, a, b in policy.groups]
        extras.append(policy.extra)
    env = make_env(spec, team, E * len(blocks), seed)
    driver.gen.manual_seed(seed)
    extra = None if extras[0] is None else torch.cat(extras)
    batch, ep = driver.rollout(env, np.tile(members, len(blocks)), eps=eps, groups=groups, extra=extra,
                                on_step=on_step)
    order = np.argsort(ep["env_ids"])
    return env, batch, ep[env.metric][order]


@torch.no_grad()
def _evaluate(run_dir, config, spec, E, R, D, zero_shot, extra_ids, seed, progress, eps, skipped, out: Path) -> dict:
    """Every checkpoint with every player: the checkpoints' envs play side by side in as few
    batched rollouts as ``MAX_ENVS`` allows (Concord first plays its recognition episodes the same
    way); each actor, generated or not, plays its own envs within the batch."""
    team, ids = _team(spec, extra_ids)
    N, X = len(spec.tasks), len(extra_ids)
    players = N + X
    probe = make_env(spec, team, 1, seed)
    info = env_info(probe)
    returns: list[list[list[float] | None]] = [[None] * N for _ in range(players)]
    missing = []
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
    policies: dict[int, TestPolicy] = {}
    if zero_shot and present and learners[present[0]].adapts_in_episode:
        for i, t in enumerate(present):  # the actor changes at every step: one checkpoint at a time
            if progress:
                progress(i, len(present))
            learner = learners[t]
            learner.gen.manual_seed(seed + t)
            env = make_env(spec, team, members.size, seed + t)
            ep = learner.test_rollout(env, members, eps)
            ret = ep[probe.metric][np.argsort(ep["env_ids"])]
            for p in range(players):
                returns[p][t - 1] = ret[members == p].tolist()
    elif present:
        probes = {t: learners[t].test_probe(eps) for t in present}
        probing = [t for t in present if probes[t] is not None]
        chunks = _chunks(present, members.size)
        n_calls, done = len(chunks) + len(_chunks(probing, R * D * players)), 0
        T = spec.env.horizon

        def stepped(t: int) -> None:
            if progress and t % 10 == 9:
                progress(done * T + t + 1, n_calls * T)

        # the episodes learners play before their test (Concord's recognition: D draws of R episodes
        # with each player), batched over checkpoints
        probe_members = np.repeat(np.arange(players), R * D)
        S = probe_members.size
        for c, chunk in enumerate(_chunks(probing, S)):
            blocks = [TestPolicy([(probes[t][0], 0, S)]) for t in chunk]
            env, batch, _ = _batched_rollout(learners[chunk[0]], spec, team, blocks, probe_members,
                                             probes[chunk[0]][1], seed + 1000 + c, stepped)
            for k, t in enumerate(chunk):
                played = Probe(env, batch.records[:, k * S:(k + 1) * S], batch.tm_actions[:, k * S:(k + 1) * S], R, D)
                policies[t] = learners[t].test_policy(members, ids, played)
            done += 1
        for t in present:
            if t not in policies:
                policies[t] = learners[t].test_policy(members, ids)
        for c, chunk in enumerate(chunks):
            blocks = [policies[t] for t in chunk]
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
    metrics = all_metrics(stream_P) if complete else dict.fromkeys(all_metrics(stream_P))  # incomplete: none
    result = {
        "format": FORMAT, "version": 1, "run": run_dir.name, "stream": spec.name, "algo": config.get("label", config["algo"]),
        "seed": config["seed"], "metric": probe.metric, "teammates": [t.label for t in spec.tasks],
        "teammate_ids": ids[:N], "checkpoints": list(range(1, N + 1)),
        "P": P[:N], "episodes": returns[:N], "complete": complete, "missing_checkpoints": missing,
        "metrics": metrics,
        "settings": {"episodes": E, "recognition_episodes": R, "recognition_draws": D, "zero_shot": zero_shot, "seed": seed, "epsilon": eps},
    }
    if X:
        result["extra"] = {"teammates": list(extra_ids), "P": P[N:], "episodes": returns[N:]}
    if skipped:  # the default eval.extra rows the zoo does not hold
        result["extra_skipped"] = list(skipped)
    if "trained_as" in config:  # eval matrix --as: the checkpoints of a run of another learner
        result["trained_as"] = config["trained_as"]
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "matrix.json", result)
    _write_csv(out / "matrix.csv", result)
    for name, record in (policies[N].records if N in policies else {}).items():  # the last checkpoint's
        write_json(out / f"{name}.json", record)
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
