"""``concordctl quickstart``: the whole pipeline on the built-in default, in minutes.

A zoo of scripted role teammates on cramped_room (a feeder, a server and an all-rounder, seconds to
build), the ``quickstart`` stream, Concord and Vanilla trained on it, their evaluation matrices, and a report.  Every stage
that already exists (the zoo entries, finished runs, evaluated matrices) is reused, so a second
call only redoes what is missing.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console

console = Console(stderr=True)

QUICK_LAYOUT = "cramped_room"
QUICK_STREAM = "quickstart"


def _invoke(args: list[str]) -> None:
    from concordctl.cli.main import app

    app(args, standalone_mode=False)


def quickstart(algos: list[str] = typer.Option(["concord", "vanilla"], "--algo",
                                               help="Learners to train and compare (repeatable)."),
               seeds: int = typer.Option(1, "--seeds", min=1, help="Seeds per learner (0, 1, ...)."),
               out: Path = typer.Option(Path("results/quickstart-report"), "--out", help="Report folder."),
               force: bool = typer.Option(False, "--force", help="Retrain and re-evaluate the runs even where they exist "
                                                                 "(the zoo is still reused)."),
               ) -> None:
    """Zoo, training, evaluation and report on the built-in default; prints the report's path."""
    from concordctl.learners.run import read_json, run_name
    from concordctl.streams import load_stream

    zoo = Path("zoo") / f"{QUICK_LAYOUT}.h5"
    console.rule("[bold]1/4 zoo")
    _invoke(["zoo", "build", "--layout", QUICK_LAYOUT, "--scripted"])
    spec = load_stream(QUICK_STREAM, zoo_override=zoo)
    console.rule("[bold]2/4 training")
    runs = []
    for algo in algos:
        for seed in range(seeds):
            run = Path("results") / run_name(spec.name, algo, seed)
            runs.append(run)
            state = run / "state.json"
            if not force and state.exists() and read_json(state).get("complete"):
                console.print(f"{run}: already trained, reused")
                continue
            args = ["train", "--stream", QUICK_STREAM, "--algo", algo, "--seed", str(seed)]
            if force:
                args.append("--force")
            elif (run / "config.json").exists():  # an interrupted run continues (same settings required)
                args.append("--resume")
            _invoke(args)
    console.rule("[bold]3/4 evaluation")
    for run in runs:
        m = run / "eval" / "matrix.json"
        if not force and m.exists() and m.stat().st_mtime >= (run / "state.json").stat().st_mtime \
                and json.loads(m.read_text())["complete"]:
            console.print(f"{run}: already evaluated, reused")
            continue
        _invoke(["eval", "matrix", "--run", str(run)])
    console.rule("[bold]4/4 report")
    _invoke(["report", "--runs", f"results/{spec.name}__*", "--out", str(out)])
