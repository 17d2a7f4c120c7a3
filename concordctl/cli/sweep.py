"""``concordctl sweep``: a grid of streams x learners x seeds, trained, evaluated and reported."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape


def sweep(file: Optional[Path] = typer.Argument(None, metavar="[SWEEP.yaml]",
                                                help="A sweep file (docs/sweeps.md); the flags below replace its fields."),
          streams: list[str] = typer.Option([], "--streams", help="Streams, comma-separated or repeated."),
          algos: list[str] = typer.Option([], "--algos", help="Learners, comma-separated or repeated."),
          seeds: list[str] = typer.Option([], "--seeds", help="Seeds, comma-separated or repeated (e.g. 0,1,2)."),
          steps_per_teammate: Optional[str] = typer.Option(None, "--steps-per-teammate",
                                                           help="Every stream's budget (e.g. 200k, 1M)."),
          results: Optional[Path] = typer.Option(None, "--results", help="Folder of the run folders (default: the "
                                                                          "file's 'results', else results/)."),
          backend: str = typer.Option("local", "--backend", help="local (a process per run) or ray (a Ray task per run)."),
          address: Optional[str] = typer.Option(None, "--address", help="Ray: auto or HOST:PORT of a running cluster "
                                                                         "(default: a new in-process one)."),
          storage: Optional[str] = typer.Option(None, "--storage", metavar="PATH_OR_URI",
                                                help="Ray: the files travel through this filesystem instead of "
                                                     "Ray's object store (a shared folder, file://, s3://, gs://, "
                                                     "hdfs://); the runs stay in --results."),
          jobs: int = typer.Option(0, "--jobs", min=0, help="Local: runs at once (0: one per core)."),
          gpu: bool = typer.Option(False, "--gpu", help="Ray: ask one GPU per run where the cluster has GPUs."),
          force: bool = typer.Option(False, "--force", help="Delete the sweep's run folders and train them again."),
          no_report: bool = typer.Option(False, "--no-report", help="Train and evaluate only; no report at the end."),
          as_json: bool = typer.Option(False, "--json", help="No live table; print the summary as one JSON object."),
          ) -> None:
    """Train, evaluate and report a grid of streams x learners x seeds.

    Trains every run of the grid (skipping finished ones, resuming the others), evaluates each
    (eval/matrix.json) and writes the report of the whole grid.

    Writes results/<stream>__<algo>__s<seed>/ per run, results/.sweeps/<name>.json (the state,
    updated while it runs), results/.logs/<name>/ (logs of failed runs) and the report folder
    (default results/<name>-report/)."""
    from concordctl.errors import ConcordError
    from concordctl.sweep.backends import LocalBackend, RayBackend
    from concordctl.sweep.driver import run_sweep
    from concordctl.sweep.spec import expand, load_sweep

    if file is None and not (streams and algos and seeds):
        raise ConcordError("sweep: give a sweep file, or all of --streams, --algos and --seeds")
    if backend not in ("local", "ray"):
        raise ConcordError(f"--backend {backend!r}: allowed: local, ray")
    if address is not None and backend != "ray":
        raise ConcordError("--address needs --backend ray")
    if storage is not None and backend != "ray":
        raise ConcordError("--storage needs --backend ray (the local backend trains in the run folders themselves)")
    spec = load_sweep(file, streams, algos, seeds, steps_per_teammate, results)
    root = spec.results
    grid = expand(spec, root)
    store = None
    if storage is not None:
        from concordctl.sweep.storage import Storage

        store = Storage.open(storage)
    back = LocalBackend(jobs) if backend == "local" else RayBackend(address, store, gpu)
    console = Console(stderr=True)
    argv = sys.argv[1:]
    hint = (f"`concordctl {shlex.join(argv)}`" if argv[:1] == ["sweep"] else "run the same `concordctl sweep` again")
    out = run_sweep(spec, grid, back, root, console, live=not as_json, force=force, report=not no_report, resume_hint=hint)
    failed = [r for r in out["runs"] if r["state"] == "failed"]
    if as_json:
        print(json.dumps(out))
    else:
        for r in failed:
            console.print(f"[red]failed[/] {escape(r['run'])}: {escape(r['error'] or '?')} (log: {escape(str(r['log']))})",
                          highlight=False, soft_wrap=True)
        if out["report"]:
            console.print(f"report: {escape(out['report'])}", highlight=False, soft_wrap=True)
    if out["interrupted"]:
        raise typer.Exit(130)
    if failed:
        raise typer.Exit(1)
