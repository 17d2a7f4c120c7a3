"""Training a learner on a stream of teammates, with a checkpoint after every teammate.

A run folder (``docs/run-format.md``) holds the resolved configuration, a checkpoint per finished
teammate (weights as ``.npz`` arrays, read back with ``allow_pickle=False``, and a JSON record),
the training curves as JSON lines and the progress.  Every task starts from the previous task's
checkpoint alone (fresh optimisers and buffers, random streams seeded from the run's seed and
the task), so a killed run resumed with ``--resume`` reproduces the uninterrupted run exactly.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from concordctl.errors import ConcordError
from concordctl import fileio
from concordctl.fileio import write_json, write_text
from concordctl.learners.algos import LEARNERS, Concord
from concordctl.learners.combat_team import CombatTeam, CombatTeamEnv
from concordctl.learners.config import LearnerConfig, settings_read_by
from concordctl.learners.core import EpisodeBuffer, Learner, epsilon_at
from concordctl.learners.teamenv import OvercookedTeamEnv
from concordctl.streams import StreamSpec, from_dict, to_dict
from concordctl.zoo.play import Team
from concordctl.zoo.store import Zoo

RUN_FORMAT = "concordctl-run"


def run_name(stream: str, algo: str, seed: int) -> str:
    return f"{stream}__{algo}__s{seed}"




def read_json(path: Path) -> Any:
    """A run folder's JSON file (config.json, state.json, meta.json), read by the one reader
    (:func:`concordctl.fileio.read_json`): its errors name the file."""
    return fileio.read_json(path, f"run record ({path.name})")


def load_team(spec: StreamSpec, zoo_path: Path | None = None):
    """The stream's teammates: an Overcooked :class:`Team` (member i plays task i), or a combat
    :class:`CombatTeam` (task i's policies, one per teammate unit)."""
    path = Path(zoo_path or spec.zoo)
    with Zoo(path) as zoo:
        if spec.env.family == "combat":
            return CombatTeam.from_records([[zoo.policy(i) for i in task.ids] for task in spec.tasks], spec.env.layout,
                                           f"stream {spec.name!r}")
        records = []
        for task in spec.tasks:
            if len(task.ids) != 1:
                raise ConcordError(f"stream {spec.name!r}: task {task.label!r} has {len(task.ids)} teammates; "
                                   "Overcooked tasks have exactly one")
            records.append(zoo.policy(task.ids[0]))
    return Team.from_records(records)


def make_env(spec: StreamSpec, team, num_envs: int, seed: int):
    if spec.env.family == "combat":
        return CombatTeamEnv(spec.env.layout, num_envs, spec.env.horizon, team, seed=seed)
    if spec.env.family != "overcooked":
        raise ConcordError(f"stream {spec.name!r}: the {spec.env.family!r} family has no learner environment")
    return OvercookedTeamEnv(spec.env.layout, num_envs, spec.env.horizon, team, seed=seed)


def env_info(env) -> dict:
    return {"obs_dim": env.obs_dim, "state_dim": env.state_dim, "n_ai": env.n_ai, "n_teammates": env.n_teammates,
            "n_actions": env.n_actions}


def checkpoint_dir(run_dir: Path, task: int) -> Path:
    """Folder of the checkpoint after 1-based task ``task``."""
    return run_dir / "checkpoints" / f"task-{task:02d}"


def save_checkpoint(run_dir: Path, learner: Learner, task: int, meta: dict) -> None:
    final = checkpoint_dir(run_dir, task)
    tmp = final.with_name(final.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    np.savez(tmp / "weights.npz", **learner.arrays())
    if isinstance(learner, Concord):
        np.savez(tmp / "recogniser.npz", **learner.recogniser_buffer())
    write_json(tmp / "meta.json", meta)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def _npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise ConcordError(f"{path}: missing") from None
    except (ValueError, OSError) as exc:
        raise ConcordError(f"{path}: not a readable weights file ({exc})") from None


def build_learner(config: dict, info: dict) -> Learner:
    algo = config["algo"]
    if algo not in LEARNERS:
        raise ConcordError(f"unknown algorithm {algo!r}; allowed: {', '.join(LEARNERS)}")
    cfg = LearnerConfig.from_overrides(config["learner"], "run config")
    return LEARNERS[algo](cfg, info, len(config["stream"]["tasks"]), int(config["seed"]))


def load_checkpoint(run_dir: Path, task: int, learner: Learner) -> dict:
    """Fill ``learner`` from the checkpoint after 1-based ``task``; returns its meta record."""
    ck = checkpoint_dir(run_dir, task)
    meta = read_json(ck / "meta.json")
    learner.load_arrays(_npz(ck / "weights.npz"), str(ck / "weights.npz"))
    if isinstance(learner, Concord):
        learner.load_recogniser_buffer(_npz(ck / "recogniser.npz"))
    return meta


def finished_tasks(run_dir: Path) -> int:
    """How many tasks have a complete checkpoint, in order from the first."""
    state = run_dir / "state.json"
    if not state.exists():
        return 0
    return int(read_json(state).get("finished_tasks", 0))


def _resolved_config(spec: StreamSpec, algo: str, seed: int, cfg: LearnerConfig, label: str) -> dict:
    return {"format": RUN_FORMAT, "version": 1, "stream": to_dict(spec), "algo": LEARNERS[algo].algo,
            "label": label, "seed": seed, "learner": cfg.to_dict()}


def run_config(spec: StreamSpec, algo: str, seed: int, overrides: dict[str, Any], label: str | None = None) -> dict:
    """The configuration a run of ``algo`` on ``spec`` records in its config.json."""
    if algo not in LEARNERS:
        raise ConcordError(f"unknown algorithm {algo!r}; allowed: {', '.join(LEARNERS)}")
    cfg = LearnerConfig.from_overrides(dict(spec.learner), f"{spec.path or spec.name}: field 'learner'")
    cfg.update(overrides, "--set")
    return _resolved_config(spec, algo, seed, cfg.resolved(), label or algo)


def config_differences(old: dict, new: dict) -> list[str]:
    """The fields in which two run configurations differ as far as training goes: ``stream`` (its
    ``learner`` block aside, which the resolved settings already hold), ``algo``, ``seed`` and
    ``learner``, where only the settings the run's learner reads count (a Concord-only setting does
    not make two Vanilla runs differ) and a setting an older record lacks counts as its default."""
    def stream(c: dict) -> dict:
        return {k: v for k, v in (c.get("stream") or {}).items() if k != "learner"}

    out = ["stream"] if stream(old) != stream(new) else []
    out += [k for k in ("algo", "seed") if old.get(k) != new.get(k)]
    algo = new.get("algo", "")
    a, b = settings_read_by(algo, old.get("learner") or {}), settings_read_by(algo, new.get("learner") or {})
    changed = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    if changed:
        out.append(f"learner ({', '.join(changed)})")
    return out


def prepare_run(spec: StreamSpec, algo: str, seed: int, overrides: dict[str, Any], out: Path | None,
                resume: bool, force: bool, label: str | None = None) -> tuple[Path, dict]:
    """The run folder and its configuration, after checking a resumed run has the same configuration."""
    label = label or algo
    config = run_config(spec, algo, seed, overrides, label)
    run_dir = Path(out) if out is not None else Path("results") / run_name(spec.name, label, seed)
    if (run_dir / "config.json").exists():
        old = read_json(run_dir / "config.json")
        if resume:
            finished_tasks(run_dir)  # a state.json that cannot be read fails here, before anything is written
            diff = config_differences(old, config)
            if diff:
                raise ConcordError(f"{run_dir}: --resume with a different configuration ({', '.join(diff)} differ); "
                                   "use the same stream and settings, or --force to start over")
        elif force:
            if old.get("format") != RUN_FORMAT:
                raise ConcordError(f"{run_dir}: not a concordctl run folder; refusing to delete it")
            shutil.rmtree(run_dir)
        else:
            raise ConcordError(f"{run_dir}: a run is already there; pass --resume to continue it or --force to "
                               "start it over")
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "config.json", config)
    return run_dir, config


def _truncate_curves(path: Path, keep_tasks: int) -> None:
    if not path.exists():
        return
    keep = []
    for line in fileio.read_text(path, "curves file").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by the interruption
        if rec.get("stage", rec.get("task", 0)) <= keep_tasks:
            keep.append(line)
    write_text(path, "".join(l + "\n" for l in keep))


ProgressFn = Callable[[dict], None]


def train(run_dir: Path, config: dict, progress: ProgressFn | None = None,
          stop_after: int | None = None) -> dict:
    """Train (or continue) the run in ``run_dir``; returns the final state record.

    ``progress`` gets a dict after every iteration (task, label, steps, return, steps/s);
    ``stop_after`` stops after that many tasks in total (used to test resuming)."""
    spec = from_dict(config["stream"])
    seed = int(config["seed"])
    cfg = LearnerConfig.from_overrides(config["learner"], f"{run_dir / 'config.json'}: field 'learner'").resolved()
    threads_before = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _train(run_dir, config, spec, seed, cfg, progress, stop_after)
    finally:
        torch.set_num_threads(threads_before)


def _train(run_dir: Path, config: dict, spec: StreamSpec, seed: int, cfg: LearnerConfig,
           progress: ProgressFn | None, stop_after: int | None) -> dict:
    team = load_team(spec)
    N = len(spec.tasks)
    probe = make_env(spec, team, 1, seed)
    learner = LEARNERS[config["algo"]](cfg, env_info(probe), N, seed)
    done = finished_tasks(run_dir)
    if done:
        load_checkpoint(run_dir, done, learner)
    curves = run_dir / "curves.jsonl"
    _truncate_curves(curves, done)
    B, T = cfg.batch_episodes * cfg.rollout_batches, spec.env.horizon
    buffer = EpisodeBuffer(cfg.buffer_episodes, T, probe.record_shape, probe.code_dtype, probe.n_ai, probe.n_teammates)
    total_steps = done * spec.steps_per_teammate
    labels = [t.label for t in spec.tasks]
    last = N if stop_after is None else min(N, stop_after)
    for task in range(done, last):
        learner.before_task(task)
        buffer.clear()
        env = make_env(spec, team, B, seed * 1000 + task)
        task_steps, t_task = 0, time.perf_counter()
        label = "all teammates" if learner.multitask else labels[task]
        while task_steps < spec.steps_per_teammate:
            t0 = time.perf_counter()
            eps = epsilon_at(cfg, task_steps)
            learner.anneal(1.0 - task_steps / spec.steps_per_teammate)
            if learner.multitask:
                members = learner.rng.permutation(np.arange(B) % N)
            else:
                members = np.full(B, task)
            batch, ep = learner.rollout(env, members, eps)
            stats: dict = {}
            for part in np.array_split(np.arange(B), cfg.rollout_batches):
                sub = batch.take(part)
                buffer.add(sub)
                stats = learner.learn(env, sub, buffer, eps)
            valid = env.masks(batch.records)[0]
            n = batch.reward.size if valid is None else int(valid.sum())  # env steps of the battles that ran
            task_steps += n
            total_steps += n
            rec = {"task": 0 if learner.multitask else task + 1, "stage": task + 1, "teammate": label,
                   "task_steps": task_steps, "total_steps": total_steps,
                   **env.curve_stats(ep),
                   "steps_per_s": n / (time.perf_counter() - t0), "epsilon": eps, **stats}
            if learner.multitask:  # the batch's sparse return with each teammate, in stream order
                per_env = batch.sparse.sum(0)
                rec["train_return_by_teammate"] = [float(per_env[members == i].mean()) if (members == i).any() else None
                                                   for i in range(N)]
            with curves.open("a") as f:
                f.write(json.dumps(rec) + "\n")
            if progress:
                progress({**rec, "tasks": N, "steps_per_teammate": spec.steps_per_teammate})
        after = learner.after_task(task, buffer, lambda n: make_env(spec, team, n, seed * 1000 + task + 500))
        meta = {"task": task + 1, "label": labels[task], "algo": learner.algo, "total_steps": total_steps,
                "task_seconds": time.perf_counter() - t_task, "after_task": after,
                "architecture": {**env_info(probe), "n_tasks": N, "actor_hidden": cfg.actor_hidden,
                                 "critic_hidden": cfg.critic_hidden}}
        save_checkpoint(run_dir, learner, task + 1, meta)
        write_json(run_dir / "state.json", {"finished_tasks": task + 1, "total_tasks": N,
                                            "complete": task + 1 == N, "total_steps": total_steps})
        if progress:
            progress({"event": "task_done", "stage": task + 1, "tasks": N, **after})
    return read_json(run_dir / "state.json") if (run_dir / "state.json").exists() else {"finished_tasks": 0}
