"""``concordctl train``: a continual learner against a stream of teammates."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

from concordctl.cli import limits


console = Console(stderr=True)


def train(stream: str = typer.Option(..., "--stream", help="A stream spec file, or a built-in name (coord_ring, quickstart, ...)."),
          algo: str = typer.Option("concord", "--algo", help="The learner: a name in concordctl/learners/registry.py (concord, vanilla, ewc, clear, oracle, l2, mas, agem, ...); a wrong one lists them all."),
          seed: int = typer.Option(0, "--seed", **limits.SEED),
          steps_per_teammate: Optional[str] = typer.Option(None, "--steps-per-teammate",
                                                           help="Override the spec's budget (e.g. 200000, 200k, 1.5M)."),
          out: Optional[Path] = typer.Option(None, "--out", help="Run folder (default results/<stream>__<algo>__s<seed>)."),
          resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run from its last finished teammate."),
          force: bool = typer.Option(False, "--force", help="Delete an existing run in the folder and start over."),
          no_human_critic: bool = typer.Option(False, "--no-human-critic",
                                               help="Ablation: the critic has no individual Q for the teammates."),
          zoo: Optional[Path] = typer.Option(None, "--zoo", help="Use this zoo file instead of the spec's."),
          set_: list[str] = typer.Option([], "--set", help="Learner setting key=value (repeatable), e.g. --set beta_reg=1.0."),
          threads: Optional[int] = typer.Option(None, "--threads", **limits.THREADS, help="Torch threads (default: the machine's cores, at most 2)."),
          quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
          profile: bool = typer.Option(False, "--profile", help="At the end, print where the run's time went."),
          ) -> None:
    """Train a continual learner on a stream of teammates.

    Trains ALGO on the stream's teammates one after another; a checkpoint after each teammate.

    Writes results/<stream>__<algo>__s<seed>/: config.json, curves.jsonl, checkpoints/task-XX/,
    state.json (see docs/run-format.md)."""
    from concordctl.streams import find_stream

    find_stream(stream)  # a missing spec file fails at once, before torch is imported
    from concordctl.learners.budget import steps_option
    from concordctl.learners.config import parse_set
    from concordctl.runs.run import run_name
    from concordctl.streams import load_stream

    steps = None if steps_per_teammate is None else steps_option(steps_per_teammate, "--steps-per-teammate")
    spec = load_stream(stream, zoo_override=zoo)
    if zoo is not None:
        spec = dataclasses.replace(spec, zoo=zoo)
    if steps is not None:
        spec = dataclasses.replace(spec, steps_per_teammate=steps)
    _warn_quick_teammates(spec)
    overrides = parse_set(set_)
    label = algo
    if no_human_critic:
        overrides["human_critic"] = False
        label = f"{algo}-nohc"
    if threads is not None:
        overrides["threads"] = threads
    run_dir = out if out is not None else Path("results") / run_name(spec.name, label, seed)
    train_and_show(spec, algo, seed, overrides, run_dir, resume=resume, force=force, label=label, quiet=quiet,
                   profile=profile, interrupted=lambda: interrupted_error(
                       run_dir, len(spec.tasks), stream, algo, seed, steps_per_teammate, zoo, set_, no_human_critic,
                       threads))


def train_and_show(spec, algo: str, seed: int, overrides: dict, run_dir: Path, *, resume: bool = False,
                   force: bool = False, label: Optional[str] = None, quiet: bool = False, profile: bool = False,
                   interrupted=None) -> None:
    """Train ``algo`` on ``spec`` into ``run_dir`` (:func:`concordctl.runs.run.prepare_run` and
    ``train``) with ``concordctl train``'s display: the run folder locked to the end, a progress bar
    (one line per teammate without a terminal) and the summary.  On Ctrl-C ``interrupted()`` gives
    the error to raise (what was kept, and how to resume)."""
    from concordctl.fileio import ensure_writable_dir
    from concordctl.runs.runfolder import lock_run

    ensure_writable_dir(run_dir, "--out")
    with lock_run(run_dir):  # held to the end: a second train into this folder is refused at once
        try:
            _train_locked(spec, algo, seed, overrides, run_dir, resume, force, label or algo, quiet, profile)
        except KeyboardInterrupt:
            if interrupted is None:
                raise
            raise interrupted() from None


def _train_locked(spec, algo, seed, overrides, run_dir, resume, force, label, quiet, profile) -> None:
    from concordctl.runs.run import budget_note, prepare_run, train as run_train

    run_dir, config = prepare_run(spec, algo, seed, overrides, run_dir, resume, force, label)
    console.print(f"[bold]{label}[/] on stream [bold]{spec.name}[/] ({len(spec.tasks)} teammates, "
                  f"{spec.steps_per_teammate:,} steps each), seed {seed} -> {run_dir}")
    note = budget_note(spec)
    if note:
        console.print(note)
    rows: list[dict] = []
    if quiet:
        state = run_train(run_dir, config, progress=lambda r: rows.append(r) if "event" not in r else None)
    elif not sys.stdout.isatty() or not console.is_terminal:
        state = run_train(run_dir, config, progress=lambda r: _plain_line(r, rows))
    else:
        state = _with_progress(run_dir, config, rows, run_train)
    _summary(rows, state, run_dir)
    if profile:
        _profile_table(state)


def _profile_table(state: dict) -> None:
    """Where the run's time went (``state.json``'s seconds by part), one row a part."""
    from rich.table import Table

    seconds = dict(state.get("seconds") or {})
    total = seconds.pop("total", 0.0)
    if not total:
        return
    names = {"rollout": "rollout (the agents' and teammates' actions, the engine)",
             "critic": "critic (targets and steps)", "actor": "actor (steps, regulariser, EWC / CLEAR terms)",
             "recogniser": "recogniser (its episodes and training)", "checkpoint": "writing checkpoints",
             "setup": "setup (zoo, engine, learner, checkpoint read, optimisers)", "ewc_fisher": "EWC's Fisher information",
             "clear_replay": "CLEAR's replay episodes", "after_task": "the end of each teammate"}
    table = Table(title=f"where the time went ({state.get('total_steps', 0):,} env steps, "
                        f"{state.get('steps_per_s', 0):,.0f} env steps/s overall)")
    for col, just in (("part", "left"), ("seconds", "right"), ("share", "right")):
        table.add_column(col, justify=just)
    for key, sec in sorted(seconds.items(), key=lambda kv: -kv[1]):
        table.add_row(names.get(key, key), f"{sec:,.1f}", f"{100 * sec / total:.1f}%")
    other = total - sum(seconds.values())
    table.add_row("other (buffers, curves, progress)", f"{other:,.1f}",
                  f"{100 * other / total:.1f}%")
    table.add_row("evaluation", "0.0", "0.0%")  # training runs no periodic evaluation; `eval matrix` does it
    table.add_row("[bold]total[/]", f"{total:,.1f}", "100%")
    console.print(table)


def _plain_line(r: dict, rows: list[dict]) -> None:
    """Without a terminal: one line per finished teammate on stdout (a log file fills as it goes)."""
    from concordctl.runs.run import fmt_seconds

    if "event" not in r:
        rows.append(r)
    elif r["event"] == "task_done":
        print(f"teammate {r['stage']}/{r['tasks']} {r['label']}: {r['task_steps']:,} steps, return "
              f"{r['train_return']:.1f}, {r['steps_per_s']:,.0f} steps/s, elapsed {fmt_seconds(r['elapsed'])}, "
              f"remaining ~{fmt_seconds(r['remaining'])}", flush=True)


def _warn_quick_teammates(spec) -> None:
    """Say so when the stream's teammates come from a quick-budget (test-only) zoo build and the
    stream does not ask for one (its ``zoo_budget``); only a family whose teammates come from
    ``zoo build --budget`` has one (its ``quick_builds``)."""
    from concordctl.teammates.store import Zoo
    from concordctl.zoo.families import get_family

    family = get_family(spec.env.family)
    if not family.quick_builds or spec.zoo_budget == "quick":
        return
    with Zoo(spec.zoo) as z:
        quick = [i for i in spec.teammate_ids if str(z.summary(i)["provenance"].get("budget")) == "quick"]
    if quick:
        console.print(f"[yellow]warning:[/] {len(quick)} of the stream's {len(spec.teammate_ids)} teammates "
                      f"({', '.join(quick[:3])}{', ...' if len(quick) > 3 else ''}) come from a quick-budget zoo "
                      f"build, which is for tests (some of its members score 0 in self-play); for the stream's "
                      f"teammates {family.build_hint(spec).replace('build it', 'rebuild the zoo')}",
                      highlight=False, soft_wrap=True)


def interrupted_error(run_dir: Path, n_tasks: int, stream: str, algo: str, seed: int, steps: Optional[str],
                 zoo: Optional[Path], set_: list[str], no_human_critic: bool, threads: Optional[int]):
    """What a Ctrl-C during training keeps (the checkpoints of the finished teammates) and the
    command that continues from the last of them."""
    import shlex

    from concordctl.errors import ConcordError, Interrupted
    from concordctl.runs.run import finished_tasks

    try:
        done = finished_tasks(run_dir)
    except ConcordError:
        done = 0
    args = ["concordctl", "train", "--stream", stream, "--algo", algo, "--seed", str(seed), "--out", str(run_dir)]
    args += (["--steps-per-teammate", steps] if steps is not None else []) + (["--zoo", str(zoo)] if zoo else [])
    args += [x for item in set_ for x in ("--set", item)] + (["--no-human-critic"] if no_human_critic else [])
    args += ["--threads", str(threads)] if threads is not None else []
    kept = (f"kept the checkpoints of the {done} finished teammate(s) of {n_tasks} in {run_dir}" if done
            else f"no teammate of {n_tasks} had finished; {run_dir} holds the configuration only")
    return Interrupted(f"{kept}; the teammate in training is redone from its start by "
                       f"`{shlex.join(args + ['--resume'])}`")


def _with_progress(run_dir, config, rows, run_train):
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    from concordctl.runs.run import fmt_seconds

    with Progress(TextColumn("{task.description}"), BarColumn(bar_width=20), TaskProgressColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console, transient=False) as bar:
        bars: dict[int, int] = {}
        job: dict = {}
        phase_bar: list = []

        def show(r: dict) -> None:
            stage = r["stage"]
            if not job:
                job["id"] = bar.add_task(f"all {r['tasks']} teammates", total=r["tasks"], info="")
                job["t0"], job["steps0"] = time.perf_counter(), r.get("total_steps", 0) - r.get("task_steps", 0)
            if r.get("event") == "phase":  # one line for the phase running now, below the teammates' bars
                if phase_bar and phase_bar[1] != (stage, r["phase"]):
                    bar.remove_task(phase_bar[0])
                    phase_bar.clear()
                if not phase_bar:
                    phase_bar[:] = [bar.add_task(f"  {stage}/{r['tasks']} {r['phase']}", total=r["total"], info=""),
                                    (stage, r["phase"])]
                bar.update(phase_bar[0], total=r["total"], completed=r["done"], visible=r["done"] < r["total"])
                return
            if r.get("event") == "task_done":
                bar.update(job["id"], completed=stage,
                           info=f"elapsed {fmt_seconds(r['elapsed'])}, remaining ~{fmt_seconds(r['remaining'])}")
                return
            if "event" in r:
                return
            rows.append(r)
            if stage not in bars:
                bars[stage] = bar.add_task(f"{stage}/{r['tasks']} {r['teammate']}",
                                           total=r["steps_per_teammate"], info="")
            bar.update(bars[stage], completed=min(r["task_steps"], r["steps_per_teammate"]),
                       info=f"ret {r['train_return']:5.1f} {r['steps_per_s'] / 1000:4.1f}k st/s")
            # the whole job: this session's pace over the steps left
            done = r["total_steps"] - job["steps0"]
            elapsed = time.perf_counter() - job["t0"]
            left = r["tasks"] * r["steps_per_teammate"] - r["total_steps"]
            bar.update(job["id"], completed=stage - 1 + r["task_steps"] / r["steps_per_teammate"],
                       info=f"elapsed {fmt_seconds(elapsed)}, remaining ~{fmt_seconds(elapsed * left / max(done, 1))}")

        return run_train(run_dir, config, progress=show)


def _summary(rows: list[dict], state: dict, run_dir: Path) -> None:
    if rows:
        sps = [r["steps_per_s"] for r in rows[1:]] or [rows[0]["steps_per_s"]]
        mean = sum(sps) / len(sps)
        console.print(f"training iterations: {mean:,.0f} env steps/s, learning included (mean over {len(sps)} "
                      f"iterations{' after the first' if len(rows) > 1 else ''})")
    if state.get("steps_per_s"):
        console.print(f"throughput: {state['steps_per_s']:,.0f} env steps/s over the whole run ({state['total_steps']:,} "
                      f"steps in {state['seconds']['total']:,.0f} s, with recognition and checkpoints)")
    console.print(f"finished {state.get('finished_tasks', 0)}/{state.get('total_tasks', '?')} teammates; run folder: "
                  f"{run_dir} (log: {run_dir / 'train.log'})")
