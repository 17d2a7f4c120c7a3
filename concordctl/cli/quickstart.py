"""``concordctl quickstart``: the whole pipeline on the built-in default, in minutes.

A zoo of scripted role teammates on cramped_room (a feeder, a server and an all-rounder, seconds to
build), the ``quickstart`` stream, Concord and Vanilla trained on it, their evaluation matrices,
and a report.  Every stage that already exists (the zoo entries, finished runs made with the spec's
current settings, evaluated matrices) is reused, so a second call only redoes what is missing.

What each step has to do is :mod:`concordctl.quickstart`'s plan; the steps call the library (the
zoo builder, the learners' training, the evaluation matrix, the report) and print what the
commands ``zoo build``, ``train``, ``eval matrix`` and ``report`` print.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer
from rich.console import Console

from concordctl.cli import limits
from concordctl.errors import ConcordError
from concordctl.quickstart import QUICK_STREAM, QUICK_THREADS

console = Console(stderr=True)


def _last_curve(run: Path) -> dict:
    """The last complete line of a run's curves.jsonl ({} while there is none)."""
    from concordctl.fileio import read_text

    try:
        lines = read_text(run / "curves.jsonl", "curves file").splitlines()
    except ConcordError:
        return {}
    for line in reversed(lines):
        try:
            return json.loads(line)
        except ValueError:
            continue
    return {}


def _train_parallel(jobs: list[tuple[Path, list[str]]], workers: int, total_steps: int) -> None:
    """Run the ``train`` commands of ``jobs`` as ``workers`` processes at a time (one torch thread
    each: on a small machine two single-thread runs side by side beat one two-thread run), with one
    progress bar per run read from its curves.  Each run's output goes to ``results/.logs/``."""
    import subprocess
    import sys
    import time

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from concordctl.errors import ConcordError

    from concordctl.runs.run import fmt_seconds

    logs = Path("results") / ".logs"
    logs.mkdir(parents=True, exist_ok=True)
    pending, running = list(jobs), {}
    t0 = time.perf_counter()
    start_steps = {run: _last_curve(run).get("total_steps", 0) for run, _ in jobs}  # resumed runs' steps so far
    done_steps = dict(start_steps)
    finished = {run: _finished_tasks(run) for run, _ in jobs}
    plain = not console.is_terminal

    def remaining() -> str:
        new = sum(done_steps.values()) - sum(start_steps.values())
        left = total_steps * len(jobs) - sum(done_steps.values())
        el = time.perf_counter() - t0
        return f"elapsed {fmt_seconds(el)}, remaining ~{fmt_seconds(el * left / new) if new else '?'}"

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console, disable=plain) as progress:
        whole = progress.add_task(f"all {len(jobs)} runs", total=total_steps * len(jobs))
        bars = {run: progress.add_task(f"{run.name}: waiting", total=total_steps) for run, _ in jobs}
        while pending or running:
            while pending and len(running) < workers:
                run, args = pending.pop(0)
                log_path = logs / f"{run.name}.log"
                log = log_path.open("w")
                # stdout is the log file, not a terminal: the run writes a line per finished teammate
                proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", *args],
                                        stdout=log, stderr=subprocess.STDOUT)
                running[run] = (proc, log, log_path)
            time.sleep(1.0)
            for run, (proc, log, log_path) in list(running.items()):
                c = _last_curve(run)
                if c:
                    done_steps[run] = c.get("total_steps", 0)
                    progress.update(bars[run], completed=c.get("total_steps", 0), description=(
                        f"{run.name}: teammate {c.get('task')} ({c.get('teammate')}), return "
                        f"{c.get('train_return', float('nan')):.1f}, {c.get('steps_per_s', 0):,.0f} steps/s"))
                k = _finished_tasks(run)
                if plain and k > finished[run]:
                    print(f"{run.name}: teammate {k} done, return {c.get('train_return', float('nan')):.1f}; "
                          f"all runs: {remaining()}", flush=True)
                finished[run] = k
                progress.update(whole, completed=sum(done_steps.values()), description=f"all {len(jobs)} runs, "
                                f"{remaining()}")
                if proc.poll() is None:
                    continue
                log.close()
                del running[run]
                if proc.returncode != 0:
                    for other, (p, lg, _) in running.items():
                        p.terminate()
                        lg.close()
                    tail = log_path.read_text(errors="replace").strip().splitlines()[-1:] or [""]
                    raise ConcordError(f"training {run} failed (exit code {proc.returncode}): {tail[0]} "
                                       f"(whole output in {log_path}); rerun `concordctl quickstart` to resume")
                progress.update(bars[run], completed=total_steps, description=f"{run.name}: trained")


def _finished_tasks(run: Path) -> int:
    from concordctl.fileio import read_json

    try:
        return int(read_json(run / "state.json", "run state").get("finished_tasks", 0))
    except (ConcordError, AttributeError, TypeError, ValueError):
        return 0


def _zoo_step() -> None:
    """``zoo build --layout cramped_room --scripted``."""
    from concordctl.cli import zoo as zoo_cli
    from concordctl.quickstart import zoo_request
    from concordctl.zoo.build import build_zoo

    display = zoo_cli.BuildDisplay()
    try:
        result = build_zoo(zoo_request(), display)
    finally:
        display.close()
    zoo_cli.print_build_result(result)


def _train_step(plan) -> None:
    """``train --stream quickstart --algo A --seed S --threads 1`` (with --force / --resume as planned),
    in this process."""
    from concordctl.cli import train as train_cli
    from concordctl.runs.run import run_name
    from concordctl.streams import load_stream

    spec = load_stream(QUICK_STREAM)
    run_dir = Path("results") / run_name(spec.name, plan.algo, plan.seed)
    train_cli.train_and_show(spec, plan.algo, plan.seed, {"threads": QUICK_THREADS}, run_dir,
                             resume=plan.action == "resume", force=plan.action == "force",
                             interrupted=lambda: train_cli.interrupted_error(
                                 run_dir, len(spec.tasks), QUICK_STREAM, plan.algo, plan.seed, None, None, [], False,
                                 QUICK_THREADS))


def _eval_step(run: Path) -> None:
    """``eval matrix --run RUN``."""
    from concordctl.cli import eval as eval_cli

    eval_cli.print_matrix(run, eval_cli.evaluate_with_progress(run))


def _report_step(pattern: str, out: Path) -> None:
    """``report --runs PATTERN --out OUT``."""
    from concordctl.cli import report as report_cli
    from concordctl.fileio import ensure_writable_dir
    from concordctl.report import build_report

    ensure_writable_dir(out, "--out")  # before reading and drawing anything
    report_cli.print_report(build_report([pattern], out=out, reference="concord"), "concord")


def quickstart(algos: list[str] = typer.Option(["concord", "vanilla"], "--algo",
                                               help="Learners to train and compare (repeatable)."),
               seeds: int = typer.Option(1, "--seeds", **limits.QUICKSTART_SEEDS, help="Seeds per learner (0, 1, ...)."),
               out: Path = typer.Option(Path("results/quickstart-report"), "--out", help="Report folder."),
               force: bool = typer.Option(False, "--force", help="Retrain and re-evaluate the runs even where they exist "
                                                                 "(the zoo is still reused)."),
               jobs: int = typer.Option(0, "--jobs", **limits.JOBS, help="Runs trained at once, one torch thread each "
                                                                 "(0: one per core, at most 2)."),
               ) -> None:
    """The whole pipeline on the built-in default: zoo, train, eval, report.

    Prints the report's path at the end."""
    from concordctl.quickstart import needs_evaluation, plan_runs, quick_zoo, report_pattern, train_args
    from concordctl.streams import load_stream

    console.rule("[bold]1/4 zoo")
    _zoo_step()
    spec = load_stream(QUICK_STREAM, zoo_override=quick_zoo())
    console.rule("[bold]2/4 training")
    plans = plan_runs(spec, algos, seeds, force)
    for plan in plans:
        if plan.differs:
            console.print(f"{plan.run}: trained with other settings ({', '.join(plan.differs)} differ), trained again")
        elif not plan.trains:
            console.print(f"{plan.run}: already trained, reused")
    todo = [plan for plan in plans if plan.trains]
    workers = jobs or min(2, os.cpu_count() or 1)
    if workers > 1 and len(todo) > 1:
        # each run a `concordctl train` process of its own, its output in results/.logs/
        _train_parallel([(plan.run, train_args(plan)) for plan in todo], workers,
                        spec.steps_per_teammate * len(spec.tasks))
    else:
        import time

        from concordctl.runs.run import fmt_seconds

        t0 = time.perf_counter()
        for i, plan in enumerate(todo):
            if i:  # the whole job's pace from the runs done so far
                el = time.perf_counter() - t0
                console.print(f"run {i + 1}/{len(todo)}; elapsed {fmt_seconds(el)}, remaining "
                              f"~{fmt_seconds(el * (len(todo) - i) / i)}")
            _train_step(plan)
    console.rule("[bold]3/4 evaluation")
    trained = {plan.run for plan in todo}
    for plan in plans:
        if not needs_evaluation(plan.run, plan.run in trained):
            console.print(f"{plan.run}: already evaluated, reused")
            continue
        _eval_step(plan.run)
    console.rule("[bold]4/4 report")
    _report_step(report_pattern(spec), out)
