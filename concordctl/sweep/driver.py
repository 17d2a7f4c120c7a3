"""The sweep's driver: prepare every run folder, hand the unfinished runs to a backend, follow them
in a live table and a status file, then write the report of the whole grid."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

from rich.console import Console
from rich.live import Live

from concordctl.errors import ConcordError
from concordctl.fileio import write_json
from concordctl.sweep.backends import Interrupted, log_path
from concordctl.sweep.progress import RunState, summary, table
from concordctl.sweep.spec import Job, SweepSpec
from concordctl.sweep.worker import evaluated, finished


def status_path(root: Path, sweep: str) -> Path:
    """Where the driver keeps the sweep's state while it runs (``--json``'s summary, updated)."""
    return root / ".sweeps" / f"{sweep}.json"


def prepare(jobs: list[Job], force: bool, delete: bool = True) -> list[RunState]:
    """Check each run folder (a run already there must have the same configuration, as ``train
    --resume`` asks; with ``force``, be a run folder, which is then deleted unless ``delete`` is
    false: a check only) and say which runs are finished and evaluated."""
    from concordctl.runs.run import RUN_FORMAT, config_differences, read_json

    states = []
    for job in jobs:
        cfg = job.run_dir / "config.json"
        if cfg.exists():
            old = read_json(cfg)
            if force:
                if old.get("format") != RUN_FORMAT:
                    raise ConcordError(f"{job.run_dir}: not a concordctl run folder; refusing to delete it")
                if delete:
                    import shutil

                    shutil.rmtree(job.run_dir)
            else:
                diff = config_differences(old, job.config)
                if diff:
                    raise ConcordError(f"{job.run_dir}: a run with another configuration is there ({', '.join(diff)} "
                                       "differ); move it away, or pass --force to train it again")
        s = RunState(name=job.name, stream=job.stream, algo=job.label, seed=job.seed, teammates=job.teammates,
                     run_dir=str(job.run_dir), steps_per_teammate=job.steps_per_teammate)
        if not force and evaluated(job.run_dir):
            s.state, s.finished_teammates = "reused", job.teammates
        else:
            s.finished_teammates = finished(job.run_dir)
        states.append(s)
    return states


def write_configs(jobs: list[Job]) -> None:
    """The new runs' config.json (only once every run was checked and the backend reached: a bad
    run or an unreachable cluster stops the sweep before anything is written)."""
    for job in jobs:
        if not (job.run_dir / "config.json").exists():
            job.run_dir.mkdir(parents=True, exist_ok=True)
            write_json(job.run_dir / "config.json", job.config)


def run_sweep(sweep: SweepSpec, jobs: list[Job], backend, root: Path, console: Console, live: bool = True,
              force: bool = False, report: bool = True, resume_hint: str = "") -> dict:
    """Run the grid; returns the summary (see :func:`concordctl.sweep.progress.summary`).  First every
    run folder is checked and the backend reached (a bad run or an unreachable cluster stops the sweep
    before anything is written). Then the writer lock of every run folder is taken and held to the end,
    as ``train`` holds its folder's: while a ``train`` or another sweep writes into one of them, the
    sweep is refused at once (:class:`concordctl.locks.LockHeld`, naming the folder and the holder's
    pid) before anything is written or deleted (``--force``)."""
    from contextlib import ExitStack

    from concordctl.runs.runfolder import lock_run

    t_start = time.time()
    checked = prepare(jobs, force, delete=False)
    if any(s.state != "reused" for s in checked) and hasattr(backend, "start"):
        backend.start()
    with ExitStack() as locks:
        for job in jobs:
            locks.enter_context(lock_run(job.run_dir))
        return _run_locked(sweep, jobs, backend, root, console, live, force, report, resume_hint, t_start)


def _run_locked(sweep: SweepSpec, jobs: list[Job], backend, root: Path, console: Console, live: bool,
                force: bool, report: bool, resume_hint: str, t_start: float) -> dict:
    states = prepare(jobs, force)  # again, under the locks: what another writer finished meanwhile counts
    by_name = {s.name: s for s in states}
    todo = [j for j, s in zip(jobs, states) if s.state != "reused"]
    status = status_path(root, sweep.name)
    write_configs(jobs)
    title = f"sweep {sweep.name}: {len(jobs)} runs, {backend.describe()}"
    last_write = [0.0]

    def save(final: bool = False, interrupted: bool = False, rep: Optional[Path] = None) -> dict:
        out = summary(sweep.name, backend.name, states, rep, interrupted, time.time() - t_start)
        if final or time.time() - last_write[0] > 1.0:
            last_write[0] = time.time()
            write_json(status, out)
        return out

    def events(name: str, rec: dict) -> None:
        s = by_name[name]
        if "received" in rec:
            s.bytes_sent.append(int(rec["received"]))
            save(final=True)  # a teammate is safe with the driver: say so at once
            return
        state = rec.get("state")
        if state == "done":
            s.state, s.ended_at = "done", time.time()
            s.finished_teammates = s.teammates
            s.metrics = rec.get("metrics")
            s.train_seconds, s.eval_seconds = rec.get("train_seconds"), rec.get("eval_seconds")
            # the run's mean over all its sessions (state.json's), not the last progress record's rate
            run_rate = (rec.get("run_state") or {}).get("steps_per_s")
            if run_rate is not None:
                s.steps_per_s = float(run_rate)
            if rec.get("bytes_sent") and not s.bytes_sent:
                s.bytes_sent = list(rec["bytes_sent"])
        elif state == "failed":
            s.state, s.error, s.ended_at = "failed", rec.get("error"), time.time()
            s.log = rec.get("log") or str(log_path(root, sweep.name, name))
        else:
            s.update(rec)
        save(final="pid" in rec or state in ("done", "failed"))

    interrupted = False
    save(final=True)
    show = Live(table(states, title, limit=_rows(console)), console=console, refresh_per_second=2,
                transient=False, auto_refresh=False) if live else None
    try:
        if show is not None:
            show.start()
        if todo:
            def tick(name: str, rec: dict) -> None:
                events(name, rec)
                if show is not None:
                    show.update(table(states, title, limit=_rows(console)), refresh=True)

            backend.run([_job_dict(j) for j in todo], tick, root, sweep.name)
    except Interrupted:
        interrupted = True
        for s in states:
            if s.state in ("queued", "running", "evaluating"):
                s.state = "interrupted"
                s.finished_teammates = finished(Path(s.run_dir))
    finally:
        if show is not None:
            show.update(table(states, title), refresh=True)
            show.stop()
            if not console.is_terminal:  # rich ends the last frame without a newline when it is not a terminal
                console.line()
    rep_path = None
    if interrupted:
        done = sum(s.state in ("done", "reused") for s in states)
        console.print(f"[yellow]interrupted[/]: {done}/{len(states)} runs finished; every run keeps its "
                      f"finished teammates. To resume: {resume_hint}")
        return save(final=True, interrupted=True)
    if report:
        from concordctl.report import build_report

        complete = [s for s in states if s.state in ("done", "reused")]
        if complete:
            rep = build_report([str(Path(s.run_dir)) for s in complete], out=sweep.report_dir, reference=sweep.reference)
            rep_path = rep.report_md
    return save(final=True, rep=rep_path)


def _rows(console: Console) -> int:
    return max(5, console.size.height - 8)


def _job_dict(job: Job) -> dict:
    return {"name": job.name, "run_dir": str(job.run_dir), "config": job.config}
