"""``concordctl train``: a continual learner against a stream of teammates."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console


console = Console(stderr=True)


def train(stream: str = typer.Option(..., "--stream", help="A stream spec file, or a built-in name (coord_ring, quickstart, ...)."),
          algo: str = typer.Option("concord", "--algo", help="concord, concord-id, vanilla, ewc, clear or oracle."),
          seed: int = typer.Option(0, "--seed"),
          steps_per_teammate: Optional[str] = typer.Option(None, "--steps-per-teammate",
                                                           help="Override the spec's budget (e.g. 200000, 200k, 1.5M)."),
          out: Optional[Path] = typer.Option(None, "--out", help="Run folder (default results/<stream>__<algo>__s<seed>)."),
          resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run from its last finished teammate."),
          force: bool = typer.Option(False, "--force", help="Delete an existing run in the folder and start over."),
          no_human_critic: bool = typer.Option(False, "--no-human-critic",
                                               help="Ablation: the critic has no individual Q for the teammates."),
          zoo: Optional[Path] = typer.Option(None, "--zoo", help="Use this zoo file instead of the spec's."),
          set_: list[str] = typer.Option([], "--set", help="Learner setting key=value (repeatable), e.g. --set beta_reg=1.0."),
          threads: Optional[int] = typer.Option(None, "--threads", min=1, help="Torch threads (default: the machine's cores, at most 2)."),
          quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
          ) -> None:
    """Train ALGO on the stream's teammates one after another; a checkpoint after each teammate.

    Writes results/<stream>__<algo>__s<seed>/: config.json, curves.jsonl, checkpoints/task-XX/,
    state.json (see docs/run-format.md)."""
    from concordctl.learners.budget import steps_option
    from concordctl.learners.config import parse_set
    from concordctl.learners.run import prepare_run, train as run_train
    from concordctl.streams import load_stream

    spec = load_stream(stream, zoo_override=zoo)
    if zoo is not None:
        spec = dataclasses.replace(spec, zoo=zoo)
    if steps_per_teammate is not None:
        spec = dataclasses.replace(spec, steps_per_teammate=steps_option(steps_per_teammate, "--steps-per-teammate"))
    overrides = parse_set(set_)
    label = algo
    if no_human_critic:
        overrides["human_critic"] = False
        label = f"{algo}-nohc"
    if threads is not None:
        overrides["threads"] = threads
    run_dir, config = prepare_run(spec, algo, seed, overrides, out, resume, force, label)
    console.print(f"[bold]{label}[/] on stream [bold]{spec.name}[/] ({len(spec.tasks)} teammates, "
                  f"{spec.steps_per_teammate:,} steps each), seed {seed} -> {run_dir}")
    rows: list[dict] = []
    try:
        if quiet:
            state = run_train(run_dir, config, progress=lambda r: rows.append(r) if "event" not in r else None)
        else:
            state = _with_progress(run_dir, config, rows, run_train)
    except KeyboardInterrupt:
        raise _interrupted(run_dir, len(spec.tasks), stream, algo, seed, steps_per_teammate, zoo, set_,
                           no_human_critic, threads) from None
    _summary(rows, state, run_dir)


def _interrupted(run_dir: Path, n_tasks: int, stream: str, algo: str, seed: int, steps: Optional[str],
                 zoo: Optional[Path], set_: list[str], no_human_critic: bool, threads: Optional[int]):
    """What a Ctrl-C during training keeps (the checkpoints of the finished teammates) and the
    command that continues from the last of them."""
    import shlex

    from concordctl.errors import ConcordError, Interrupted
    from concordctl.learners.run import finished_tasks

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

    with Progress(TextColumn("{task.description}"), BarColumn(bar_width=20), TaskProgressColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console, transient=False) as bar:
        bars: dict[int, int] = {}

        def show(r: dict) -> None:
            stage = r["stage"]
            if "event" in r:
                return
            rows.append(r)
            if stage not in bars:
                bars[stage] = bar.add_task(f"{stage}/{r['tasks']} {r['teammate']}",
                                           total=r["steps_per_teammate"], info="")
            bar.update(bars[stage], completed=min(r["task_steps"], r["steps_per_teammate"]),
                       info=f"ret {r['train_return']:5.1f} {r['steps_per_s'] / 1000:4.1f}k st/s")

        return run_train(run_dir, config, progress=show)


def _summary(rows: list[dict], state: dict, run_dir: Path) -> None:
    if rows:
        sps = [r["steps_per_s"] for r in rows[1:]] or [rows[0]["steps_per_s"]]
        mean = sum(sps) / len(sps)
        console.print(f"throughput: {mean:,.0f} env steps/s, learning included (mean over {len(sps)} iterations"
                      f"{' after the first' if len(rows) > 1 else ''})")
    console.print(f"finished {state.get('finished_tasks', 0)}/{state.get('total_tasks', '?')} teammates; run folder: "
                  f"{run_dir}")
