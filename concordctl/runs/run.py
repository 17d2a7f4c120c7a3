"""Training a learner on a stream of teammates, with a checkpoint after every teammate.

A run folder (``docs/run-format.md``) holds the resolved configuration, a checkpoint per finished
teammate (weights as ``.npz`` arrays, read back with ``allow_pickle=False``, and a JSON record),
the training curves as JSON lines and the progress.  Every task starts from the previous task's
checkpoint alone (fresh optimisers and buffers, random streams seeded from the run's seed and
the task), so a killed run resumed with ``--resume`` reproduces the uninterrupted run exactly.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from concordctl.errors import ConcordError
from concordctl import fileio
from concordctl.fileio import write_json, write_text
from concordctl.runs import runfolder
from concordctl.learners.registry import LEARNERS, LearnerConfig, record_settings, settings_read_by
from concordctl.learners.core import EpisodeBuffer, Learner, epsilon_at
from concordctl.learners.teamenv import env_info
from concordctl.streams import StreamSpec, from_dict, to_dict
from concordctl.zoo.families import get_family
from concordctl.threads import torch_threads

RUN_FORMAT = "concordctl-run"


def run_name(stream: str, algo: str, seed: int) -> str:
    return f"{stream}__{algo}__s{seed}"




def read_json(path: Path) -> Any:
    """A run folder's JSON file (config.json, state.json, meta.json): its errors name the file."""
    return runfolder.read_json_file(path)


def load_team(spec: StreamSpec, zoo_path: Path | None = None):
    """The stream's teammates, as its family's team env takes them (member i plays task i):
    Overcooked, a :class:`concordctl.teammates.play.Team`; combat, a
    :class:`concordctl.learners.combat_team.CombatTeam` (task i's policies, one per teammate unit)."""
    return get_family(spec.env.family).load_team(spec, Path(zoo_path or spec.zoo))


def make_env(spec: StreamSpec, team, num_envs: int, seed: int):
    """The learner's team env of the stream's family (:meth:`EnvFamily.make_env`)."""
    return get_family(spec.env.family).make_env(spec, team, num_envs, seed)


def checkpoint_dir(run_dir: Path, task: int) -> Path:
    """Folder of the checkpoint after 1-based task ``task``."""
    return run_dir / "checkpoints" / f"task-{task:02d}"


def save_checkpoint(run_dir: Path, learner: Learner, task: int, meta: dict) -> None:
    final = checkpoint_dir(run_dir, task)
    tmp = final.with_name(final.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name, arrays in learner.state().items():  # weights.npz, and what else the learner keeps
        np.savez(tmp / f"{name}.npz", **arrays)
    write_json(tmp / "meta.json", meta)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def _npz(path: Path) -> dict[str, np.ndarray]:
    return runfolder.read_npz(path)


def build_learner(config: dict, info: dict) -> Learner:
    algo = config["algo"]
    if algo not in LEARNERS:
        raise ConcordError(f"unknown algorithm {algo!r}; allowed: {', '.join(LEARNERS)}")
    cfg = LearnerConfig.from_overrides(record_settings(config["learner"]), "run config")
    return LEARNERS[algo](cfg, info, len(config["stream"]["tasks"]), int(config["seed"]))


def load_checkpoint(run_dir: Path, task: int, learner: Learner) -> dict:
    """Fill ``learner`` from the checkpoint after 1-based ``task``; returns its meta record."""
    ck = checkpoint_dir(run_dir, task)
    meta = runfolder.read_meta(ck / "meta.json")
    learner.load_state({name: _npz(ck / f"{name}.npz") for name in learner.state_files}, str(ck))
    return meta


def finished_tasks(run_dir: Path, n_tasks: int | None = None) -> int:
    """How many tasks have a complete checkpoint, in order from the first."""
    return runfolder.read_state(run_dir, n_tasks)["finished_tasks"]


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
    if (runfolder.check_run_dir(run_dir) / "config.json").exists():
        old = runfolder.read_config(run_dir) if resume else runfolder.read_json_file(run_dir / "config.json")
        if resume:
            finished_tasks(run_dir)  # a state.json that cannot be read fails here, before anything is written
            diff = config_differences(old, config)
            if diff:
                raise ConcordError(f"{run_dir}: --resume with a different configuration ({', '.join(diff)} differ); "
                                   "use the same stream and settings, or --force to start over")
        elif force:
            if not isinstance(old, dict) or old.get("format") != RUN_FORMAT:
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
        if not isinstance(rec, dict) or not isinstance(rec.get("stage", rec.get("task", 0)), int):
            raise ConcordError(f"{path}: line {line[:60]!r} is not a curve record (an object with an integer 'stage')")
        if rec.get("stage", rec.get("task", 0)) <= keep_tasks:
            keep.append(line)
    write_text(path, "".join(l + "\n" for l in keep))


ProgressFn = Callable[[dict], None]


def planned_task_steps(spec: StreamSpec) -> int:
    """The env steps a run trains on each teammate for the stream's ``steps_per_teammate``.

    A run learns from whole episodes, and the last iteration of a teammate rolls out only as many
    episodes as the budget still needs: in Overcooked, where every episode runs the whole horizon,
    that is exactly the budget when it is a multiple of the horizon, and the budget rounded up to
    whole episodes otherwise.  Battles (combat maps) end early, so there the count is the budget
    plus less than one battle (this returns the budget).  Each family says which
    (:meth:`EnvFamily.planned_task_steps`)."""
    return get_family(spec.env.family).planned_task_steps(spec)


def budget_note(spec: StreamSpec) -> str | None:
    """One line saying how the trained steps differ from the asked budget (None when they do not)."""
    return get_family(spec.env.family).budget_note(spec)


class RunLog:
    """``<run>/train.log``: one timestamped line per phase start and end, per finished teammate, and
    the run's final numbers (appended to, so a resumed run continues its log)."""

    def __init__(self, path: Path):
        self.path = path

    def __call__(self, text: str) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        with self.path.open("a") as f:  # a log grows line by line; a cut run keeps what it wrote
            f.write(f"{stamp}  {text}\n")


def fmt_seconds(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


def train(run_dir: Path, config: dict, progress: ProgressFn | None = None,
          stop_after: int | None = None) -> dict:
    """Train (or continue) the run in ``run_dir``; returns the final state record.

    ``progress`` gets a dict after every iteration (task, label, steps, return, steps/s) and events
    (``"event"``: ``phase`` with ``phase``, ``done``, ``total`` while a phase after a teammate's
    training runs (``done == total`` when it ends), ``task_done`` after each teammate's checkpoint,
    with the whole job's elapsed and estimated remaining seconds); ``stop_after`` stops after that
    many tasks in total (used to test resuming)."""
    spec = from_dict(config["stream"])
    seed = int(config["seed"])
    cfg = LearnerConfig.from_overrides(record_settings(config["learner"]),
                                       f"{run_dir / 'config.json'}: field 'learner'").resolved()
    with torch_threads(cfg.threads):
        return _train(run_dir, config, spec, seed, cfg, progress, stop_after)


def _train(run_dir: Path, config: dict, spec: StreamSpec, seed: int, cfg: LearnerConfig,
           progress: ProgressFn | None, stop_after: int | None) -> dict:
    t_start = time.perf_counter()
    log = RunLog(run_dir / "train.log")
    team = load_team(spec)
    N = len(spec.tasks)
    probe = make_env(spec, team, 1, seed)
    learner = LEARNERS[config["algo"]](cfg, env_info(probe), N, seed)
    done = finished_tasks(run_dir, N)
    budget = spec.steps_per_teammate
    planned = planned_task_steps(spec)
    total_steps = 0  # env steps trained so far: the count the last checkpoint recorded
    if done:
        meta = load_checkpoint(run_dir, done, learner)
        total_steps = int(meta.get("total_steps", done * planned))
    curves = run_dir / "curves.jsonl"
    _truncate_curves(curves, done)
    B, T = cfg.batch_episodes * cfg.rollout_batches, spec.env.horizon
    buffer = EpisodeBuffer(cfg.buffer_episodes, T, probe.record_shape, probe.code_dtype, probe.n_ai, probe.n_teammates)
    labels = [t.label for t in spec.tasks]
    last = N if stop_after is None else min(N, stop_after)
    log(f"{'resumed' if done else 'started'} {config.get('label', config['algo'])} on {spec.name}: teammates "
        f"{done + 1}-{last} of {N}, {planned:,} env steps each (asked {budget:,}), seed {seed}, "
        f"{cfg.threads} torch thread(s)")
    note = budget_note(spec)
    if note:
        log(note)
    timings = learner.timings
    prior = _read_timings(run_dir)  # a resumed run's seconds so far
    here = machine()
    machines = _read_machines(run_dir)
    machines += [here] if here not in machines else []  # every machine a session of the run trained on
    sessions_steps = 0

    def phase(name: str, i: int, n: int) -> None:
        if progress:
            progress({"event": "phase", "stage": task + 1, "tasks": N, "phase": name, "done": i, "total": n})

    learner.phase_progress = phase
    timings["setup"] = time.perf_counter() - t_start  # the zoo, the engine, the learner, the checkpoint
    for task in range(done, last):
        t_before = time.perf_counter()
        learner.before_task(task)  # new optimisers: the first one imports torch's compiler (seconds)
        timings["setup"] += time.perf_counter() - t_before
        buffer.clear()
        env = make_env(spec, team, B, seed * 1000 + task)
        short_envs: dict[int, Any] = {}
        task_steps, t_task = 0, time.perf_counter()
        label = "all teammates" if learner.multitask else labels[task]
        log(f"teammate {task + 1}/{N} ({label}): training")
        episode_steps, rets = float(T), []
        while task_steps < budget:
            t0 = time.perf_counter()
            eps = epsilon_at(cfg, task_steps)
            learner.anneal(1.0 - task_steps / budget)
            b = B
            if budget - task_steps < B * episode_steps:  # the last iteration: only the episodes still needed
                b = max(1, min(B, math.ceil((budget - task_steps) / episode_steps)))
            if b < B:
                if b not in short_envs:
                    short_envs[b] = make_env(spec, team, b, seed * 1000 + task + 900)
                it_env = short_envs[b]
            else:
                it_env = env
            if learner.multitask:
                members = learner.rng.permutation(np.arange(b) % N)
            else:
                members = np.full(b, task)
            t_roll = time.perf_counter()
            batch, ep = learner.rollout(it_env, members, eps)
            timings["rollout"] = timings.get("rollout", 0.0) + time.perf_counter() - t_roll
            stats: dict = {}
            for part in np.array_split(np.arange(b), min(cfg.rollout_batches, b)):
                sub = batch.take(part)
                buffer.add(sub)
                stats = learner.learn(it_env, sub, buffer, eps)
            valid = it_env.masks(batch.records)[0]
            n = batch.reward.size if valid is None else int(valid.sum())  # env steps of the battles that ran
            episode_steps = max(1.0, n / b)
            task_steps += n
            total_steps += n
            sessions_steps += n
            rec = {"task": 0 if learner.multitask else task + 1, "stage": task + 1, "teammate": label,
                   "task_steps": task_steps, "total_steps": total_steps, "episodes": b,
                   **it_env.curve_stats(ep),
                   "steps_per_s": n / (time.perf_counter() - t0), "epsilon": eps, **stats}
            rets.append(rec["train_return"])
            if learner.multitask:  # the batch's sparse return with each teammate, in stream order
                per_env = batch.sparse.sum(0)
                rec["train_return_by_teammate"] = [float(per_env[members == i].mean()) if (members == i).any() else None
                                                   for i in range(N)]
            with curves.open("a") as f:
                f.write(json.dumps(rec) + "\n")
            if progress:
                progress({**rec, "tasks": N, "steps_per_teammate": planned})
        t_train = time.perf_counter() - t_task
        log(f"teammate {task + 1}/{N}: trained {task_steps:,} env steps in {fmt_seconds(t_train)} "
            f"({task_steps / max(t_train, 1e-9):,.0f} steps/s), last return {rets[-1]:.1f}")
        t_after = time.perf_counter()
        after = learner.after_task(task, buffer, lambda n: make_env(spec, team, n, seed * 1000 + task + 500))
        t_after = time.perf_counter() - t_after
        timings[learner.after_task_part] = timings.get(learner.after_task_part, 0.0) + t_after
        if t_after >= 0.5:
            log(f"teammate {task + 1}/{N}: {learner.after_task_name} took {fmt_seconds(t_after)}"
                + "".join(f", {k} {v:.4g}" if isinstance(v, float) else f", {k} {v}" for k, v in after.items()))
        phase("writing the checkpoint", 0, 1)
        t_ck = time.perf_counter()
        meta = {"task": task + 1, "label": labels[task], "algo": learner.algo, "task_steps": task_steps,
                "total_steps": total_steps, "task_seconds": time.perf_counter() - t_task, "after_task": after,
                "architecture": {**env_info(probe), "n_tasks": N, "actor_hidden": cfg.actor_hidden,
                                 "critic_hidden": cfg.critic_hidden}}
        save_checkpoint(run_dir, learner, task + 1, meta)
        timings["checkpoint"] = timings.get("checkpoint", 0.0) + time.perf_counter() - t_ck
        phase("writing the checkpoint", 1, 1)
        elapsed = time.perf_counter() - t_start
        # the whole job's remaining time at this session's pace (training and what follows each teammate)
        left_steps = planned * (last - task - 1)
        remaining = elapsed * left_steps / max(sessions_steps, 1)
        seconds = {k: prior.get(k, 0.0) + v for k, v in timings.items()}
        seconds["total"] = prior.get("total", 0.0) + elapsed
        state = {"finished_tasks": task + 1, "total_tasks": N, "complete": task + 1 == N, "total_steps": total_steps,
                 "steps_per_teammate": planned, "seconds": seconds,
                 "steps_per_s": (total_steps) / max(seconds["total"], 1e-9), "machines": machines}
        write_json(run_dir / "state.json", state)
        log(f"teammate {task + 1}/{N} done: {task_steps:,} steps, return {rets[-1]:.1f}, elapsed {fmt_seconds(elapsed)}, "
            f"remaining ~{fmt_seconds(remaining)}")
        if progress:
            progress({"event": "task_done", "stage": task + 1, "tasks": N, "label": labels[task],
                      "task_steps": task_steps, "total_steps": total_steps, "train_return": rets[-1],
                      "steps_per_s": task_steps / max(time.perf_counter() - t_task, 1e-9), "elapsed": elapsed,
                      "remaining": remaining, **after})
    state = read_json(run_dir / "state.json") if (run_dir / "state.json").exists() else {"finished_tasks": 0}
    if sessions_steps:
        elapsed = time.perf_counter() - t_start
        log(f"finished {state['finished_tasks']}/{N} teammates: {total_steps:,} env steps in all; this session "
            f"{sessions_steps:,} steps in {fmt_seconds(elapsed)}, {sessions_steps / elapsed:,.0f} env steps/s with "
            f"learning, recognition and checkpoints; " + ", ".join(
                f"{k} {fmt_seconds(v)}" for k, v in sorted(learner.timings.items(), key=lambda kv: -kv[1])))
    return state


def machine() -> str:
    """This machine in one line, for a run's ``state.json``: the CPU's model name (``/proc/cpuinfo``,
    else ``platform.processor()``), its logical cores, whether it multiplies bfloat16 in hardware, and
    the torch build and its thread count now (inside a run: the run's), e.g. ``AMD EPYC, 2 cores, no bfloat16, torch
    2.13.0+cpu, 1 thread``."""
    import platform

    import torch

    from concordctl.learners.nets import cpu_has_bf16

    name = ""
    try:
        with open("/proc/cpuinfo") as f:
            name = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "")
    except OSError:
        pass
    name = name or platform.processor() or platform.machine() or "unknown CPU"
    threads = torch.get_num_threads()
    return (f"{name}, {os.cpu_count()} cores, {'bfloat16' if cpu_has_bf16() else 'no bfloat16'}, "
            f"torch {torch.__version__}, {threads} thread{'s' if threads != 1 else ''}")


def _read_machines(run_dir: Path) -> list[str]:
    """The machines a resumed run's ``state.json`` records for its earlier sessions."""
    try:
        got = read_json(run_dir / "state.json").get("machines") or []
    except ConcordError:
        return []
    return [str(m) for m in got] if isinstance(got, list) else []


def _read_timings(run_dir: Path) -> dict[str, float]:
    """The seconds by phase a run's ``state.json`` holds from its earlier sessions."""
    try:
        return {k: float(v) for k, v in (read_json(run_dir / "state.json").get("seconds") or {}).items()}
    except ConcordError:
        return {}
