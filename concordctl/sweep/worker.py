"""What a sweep worker does with one run: train it (from its last finished teammate), then evaluate it.

Two ways, one per kind of backend:

* in place (``--backend local``): the run folder is the driver's own ``results/<run>``; training
  writes there as ``concordctl train`` does, and a rerun resumes from the folder;
* through a sink (``--backend ray``): the worker may be on a machine that does not see the driver's
  disk.  It asks the sink for the run folder as the driver has it (nothing, or the teammates
  finished so far), rebuilds it in a scratch folder, trains there, and after every finished
  teammate sends the folder's new and changed files (``{relpath: bytes}``) back to the sink, which
  writes them atomically where the driver keeps its runs.  The files travel through Ray's object
  store, or (``--storage``) through a filesystem both sides open (:mod:`concordctl.sweep.storage`).
  A worker that dies loses at most the teammate it was on: the retried task asks the sink again
  and resumes from the last teammate the sink received.

The learner itself is :func:`concordctl.runs.run.train` and the matrix
:func:`concordctl.evaluation.matrix.evaluate_run`, called as they are; the worker only watches the
run folder between teammates (``train``'s ``task_done`` progress event, sent once the checkpoint
and ``state.json`` are on disk).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Optional

from concordctl.errors import ConcordError
from concordctl.fileio import read_json, write_atomic

# config.json is the driver's (written before the run is scheduled); files being written are skipped
_NOT_SENT = ("config.json",)
PROGRESS_EVERY_S = 1.0


def evaluated(run_dir: Path) -> bool:
    """A complete run whose complete matrix is at least as new as its last checkpoint."""
    m, s = run_dir / "eval" / "matrix.json", run_dir / "state.json"
    try:
        if not read_json(s, "run state").get("complete"):
            return False
        return read_json(m, "evaluation matrix").get("complete", False) and m.stat().st_mtime >= s.stat().st_mtime
    except (ConcordError, OSError, AttributeError):
        return False


def finished(run_dir: Path) -> int:
    try:
        return int(read_json(run_dir / "state.json", "run state").get("finished_tasks", 0))
    except (ConcordError, AttributeError, TypeError, ValueError):
        return 0


def _is_temp(rel: str) -> bool:
    return any(".tmp" in part for part in Path(rel).parts)


def run_files(run_dir: Path, include_eval: bool = True) -> dict[str, tuple[int, int]]:
    """Relative path -> (size, mtime_ns) of the run folder's finished files."""
    out = {}
    for p in sorted(run_dir.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(run_dir).as_posix()
        if rel in _NOT_SENT or _is_temp(rel) or (not include_eval and rel.startswith("eval/")):
            continue
        st = p.stat()
        out[rel] = (st.st_size, st.st_mtime_ns)
    return out


def _safe_rel(rel: str) -> Path:
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise ValueError(f"refusing to write {rel!r} outside the run folder")
    return p


def write_files(run_dir: Path, files: dict[str, bytes]) -> int:
    """Write ``files`` into ``run_dir``, each atomically, ``state.json`` last (so the folder never
    claims a teammate whose checkpoint is not complete); returns the bytes written."""
    order = sorted(files, key=lambda r: (r == "state.json", r))
    for rel in order:
        data = files[rel]
        write_atomic(run_dir / _safe_rel(rel), lambda tmp, data=data: tmp.write_bytes(data))
    return sum(len(v) for v in files.values())


def read_files(run_dir: Path, include_eval: bool = False) -> dict[str, bytes]:
    """The run folder's files as ``{relpath: bytes}`` (what a worker needs to resume it)."""
    if not run_dir.is_dir():
        return {}
    return {rel: (run_dir / rel).read_bytes() for rel in run_files(run_dir, include_eval)}


def node_name() -> str:
    try:
        import ray

        if ray.is_initialized():
            return ray.util.get_node_ip_address()
    except Exception:  # pragma: no cover - outside Ray
        pass
    return socket.gethostname()


def progress_record(rec: dict) -> dict:
    """What the driver is told of one of ``train``'s progress records (``runs.run.train``): a finished
    teammate; a phase after a teammate's training (``event: phase``: the recogniser's epochs, ...),
    with no step counts; or a training iteration, with its steps, rate and return."""
    out = {"state": "running", "teammate": rec["stage"], "tasks": rec["tasks"]}
    event = rec.get("event")
    if event == "task_done":
        return {**out, "done_teammate": True, "phase": None}
    if event == "phase":
        return {**out, "phase": f"{rec['phase']} {rec['done']}/{rec['total']}"}
    return {**out, "task_steps": rec["task_steps"], "steps_per_teammate": rec["steps_per_teammate"],
            "steps_per_s": rec["steps_per_s"], "train_return": rec.get("train_return"), "phase": None}


def _train_and_evaluate(run_dir: Path, config: dict, report: Callable[[dict], None],
                        on_teammate: Callable[[dict], None]) -> dict:
    """Train (continuing from the folder's last teammate), then evaluate unless already done."""
    from concordctl.evaluation.matrix import evaluate_run
    from concordctl.runs.run import train

    last = [0.0]

    def progress(rec: dict) -> None:
        if rec.get("event") == "task_done":
            on_teammate(rec)
        now = time.monotonic()
        if rec.get("event") == "task_done" or now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            report(progress_record(rec))

    t0 = time.perf_counter()
    state = train(run_dir, config, progress=progress)
    train_s = time.perf_counter() - t0
    report({"state": "evaluating"})
    t0 = time.perf_counter()
    result = evaluate_run(run_dir)
    return {"run_state": state, "metrics": result["metrics"], "train_seconds": train_s,
            "eval_seconds": time.perf_counter() - t0}


def run_in_place(job: dict, report: Callable[[dict], None]) -> dict:
    """The local backend: train and evaluate ``job['run_dir']`` where it is."""
    run_dir = Path(job["run_dir"])
    report({"state": "running", "pid": os.getpid(), "node": node_name(), "start_teammate": finished(run_dir)})
    if evaluated(run_dir):
        return {"run_state": read_json(run_dir / "state.json", "run state"), "skipped": True}
    return _train_and_evaluate(run_dir, job["config"], report, lambda rec: None)


def run_through_sink(job: dict, zoo_bytes: Optional[bytes], sink: Any, report: Callable[[dict], None],
                     call: Callable[[Any], Any] = lambda x: x) -> dict:
    """The Ray backend: rebuild the run from the sink in a scratch folder, train and evaluate there,
    and send every teammate's files back.  ``sink`` has ``snapshot(name)`` and ``put(name, files)``
    (``call`` turns what they return into its value: an object's value for a Ray actor's call)."""
    name = job["name"]
    scratch = Path(tempfile.mkdtemp(prefix=f"concordctl-sweep-{name}-"))
    sent_bytes: list[int] = []
    try:
        run_dir = scratch / name
        run_dir.mkdir()
        have = call(sink.snapshot(name))
        write_files(run_dir, have)
        config = job["config"]
        if zoo_bytes is not None:  # the teammates travel with the task; the recorded config keeps the driver's path
            zoo = scratch / "zoo" / Path(config["stream"]["zoo"]).name
            zoo.parent.mkdir()
            zoo.write_bytes(zoo_bytes)
            config = {**config, "stream": {**config["stream"], "zoo": str(zoo)}}
        # evaluate_run reads config.json; this copy (with the scratch zoo) is never sent back
        (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")
        sent = run_files(run_dir)
        report({"state": "running", "pid": os.getpid(), "node": node_name(), "start_teammate": finished(run_dir)})

        def send(include_eval: bool) -> None:
            now = run_files(run_dir, include_eval)
            new = {rel: (run_dir / rel).read_bytes() for rel, st in now.items() if sent.get(rel) != st}
            if new:
                call(sink.put(name, new))
                sent.update({rel: now[rel] for rel in new})
                sent_bytes.append(sum(len(b) for b in new.values()))

        out = _train_and_evaluate(run_dir, config, report, lambda rec: send(False))
        send(True)
        out["bytes_sent"] = sent_bytes
        return out
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
