"""``concordctl eval``: evaluation matrices P_i(t) of trained runs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from concordctl.cli import limits

app = typer.Typer(help="Evaluate trained runs.\n\nThe matrix P_i(t) of returns with every teammate after every teammate.",
                  no_args_is_help=True)
console = Console()


@app.command("matrix")
def matrix(run: Path = typer.Option(..., "--run", help="A run folder written by `concordctl train`."),
           episodes: Optional[int] = typer.Option(None, "--episodes", **limits.EPISODES,
                                                  help="Test episodes per teammate and checkpoint (default: the stream's)."),
           recognition_episodes: Optional[int] = typer.Option(None, "--recognition-episodes", **limits.RECOGNITION_EPISODES,
                                                              help="Concord: episodes played to recognise the teammate."),
           recognition_draws: Optional[int] = typer.Option(None, "--recognition-draws", **limits.RECOGNITION_DRAWS,
                                                           help="Concord: independent recognitions of each teammate, "
                                                                "the test episodes shared out among them; a divisor "
                                                                "of the test episodes (default: the stream's "
                                                                "eval.recognition_draws, else one per test episode)."),
           zero_shot: bool = typer.Option(False, "--zero-shot", help="Concord: recognise within the test episode instead."),
           extra: list[str] = typer.Option([], "--extra", help="A zoo policy outside the stream to evaluate with too (repeatable)."),
           seed: int = typer.Option(12345, "--seed", **limits.SEED, help="Seed of the evaluation episodes."),
           epsilon: Optional[float] = typer.Option(None, "--epsilon", min=0.0, max=1.0, callback=limits.finite,
                                                   help="Share of uniformly random actions mixed into the AI "
                                                        "agents' policy (default: the stream's eval.epsilon, 0 "
                                                        "unless set)."),
           as_algo: Optional[str] = typer.Option(None, "--as", metavar="LEARNER",
                                                 help="Evaluate the checkpoints as another learner whose "
                                                      "training is the run's, step for step: a concord run "
                                                      "as concord-id (told the teammate). Writes "
                                                      "RUN/eval/as-LEARNER/."),
           as_json: bool = typer.Option(False, "--json", help="Print the matrix record as one JSON object."),
           ) -> None:
    """The matrix P_i(t) of a trained run.

    P_i(t) for every checkpoint t and teammate i; writes RUN/eval/matrix.json, matrix.csv (and
    embeddings.json for Concord); with --as concord-id, the same files in RUN/eval/as-concord-id/."""
    from concordctl.errors import ConcordError

    if not (run / "config.json").exists():
        raise ConcordError(f"{run}: not a run folder (no config.json); train one with `concordctl train`")
    result = evaluate_with_progress(run, episodes, recognition_episodes, zero_shot, extra, seed, epsilon,
                                    quiet=as_json, as_algo=as_algo, recognition_draws=recognition_draws)
    if as_json:
        print(json.dumps(result))
        return
    print_matrix(run, result, as_algo if "trained_as" in result else None)


def evaluate_with_progress(run: Path, episodes: Optional[int] = None, recognition_episodes: Optional[int] = None,
                           zero_shot: bool = False, extra: Optional[list[str]] = None, seed: int = 12345,
                           epsilon: Optional[float] = None, quiet: bool = False, as_algo: Optional[str] = None,
                           recognition_draws: Optional[int] = None) -> dict:
    """:func:`concordctl.evaluation.matrix.evaluate_run` with ``eval matrix``'s progress bar (none
    if ``quiet``), after checking that RUN/eval/ can be written; returns the matrix record."""
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from concordctl.evaluation.matrix import evaluate_run
    from concordctl.fileio import ensure_writable_dir

    ensure_writable_dir(run / "eval", "--run")  # the matrix goes to RUN/eval/: checked before the work
    with Progress(TextColumn("evaluating every checkpoint with every teammate"), BarColumn(), TaskProgressColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(),
                  console=Console(stderr=True), transient=True, disable=quiet) as bar:
        task = bar.add_task("eval", total=None)

        def show(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        return evaluate_run(run, episodes, recognition_episodes, zero_shot, list(extra or []), seed, progress=show,
                            epsilon=epsilon, as_algo=as_algo, recognition_draws=recognition_draws)


def print_matrix(run: Path, result: dict, as_algo: Optional[str] = None) -> None:
    """``eval matrix``'s table of P_i(t), its metrics and notes, and the file it wrote."""
    table = Table(title=f"{result['run']}{' as ' + result['algo'] if 'trained_as' in result else ''}: P_i(t), mean {result['metric']} ({result['settings']['episodes']} episodes)")
    table.add_column("teammate i \\ after t")
    for t in range(1, len(result["teammates"]) + 1):
        table.add_column(str(t), justify="right")
    rows = list(zip(result["teammates"], result["P"]))
    if "extra" in result:
        rows += [(f"{n} (outside)", p) for n, p in zip(result["extra"]["teammates"], result["extra"]["P"])]
    cell = "{:.2f}" if result["metric"] == "win_rate" else "{:.1f}"  # win rates are fractions
    for name, row in rows:
        table.add_row(name, *("-" if v is None else cell.format(v) for v in row))
    console.print(table)
    m = result["metrics"]
    fmt = lambda v: "n/a" if v is None else f"{v:.2f}"
    console.print(f"average {fmt(m['average'])}   forgetting {fmt(m['forgetting'])}   forward transfer "
                  f"{fmt(m['forward_transfer'])}")
    for skipped in result.get("extra_skipped", []):
        console.print(f"[yellow]{skipped} (the default eval.extra: human) is not in the zoo: not evaluated; "
                      f"`concordctl zoo build --bc-human` builds it[/]")
    if result["missing_checkpoints"]:
        console.print(f"[yellow]incomplete: no checkpoint after teammate(s) {result['missing_checkpoints']}[/]")
    from concordctl.runs.runfolder import eval_dir

    console.print(f"wrote {eval_dir(run, as_algo) / 'matrix.json'}")
