"""Where the runs of a sweep execute.

* :class:`LocalBackend`: one process per run (spawned, one torch thread each), as many at once as
  ``workers`` (default: the machine's cores), training in place in the driver's run folders.
* :class:`RayBackend`: one Ray task per run, each asking for one CPU (or one GPU), on whatever
  cluster ``ray.init`` reaches (in-process without ``--address``).  The run folders travel
  through Ray's object store to a :class:`Sink` actor pinned to the driver's node, which writes
  them under the driver's results folder; with ``--storage`` they travel through a filesystem
  instead (:mod:`concordctl.sweep.storage`) and only small messages pass through Ray.  A task
  whose worker dies is retried by Ray and resumes from the sink's copy.

Both call ``events(name, record)`` as runs start, progress and end (``record['state']``:
``running``, ``evaluating``, ``done`` or ``failed``), and raise :class:`Interrupted` on Ctrl-C
after stopping their workers.
"""

from __future__ import annotations

import os
import socket
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Optional

from concordctl.cluster import connect, first_line
from concordctl.errors import ConcordError

Events = Callable[[str, dict], None]
RETRIES = 3  # a worker that dies (killed, out of memory, node lost) is retried this many times


class Interrupted(Exception):
    """Ctrl-C on the driver; the workers are stopped, what they had finished is kept."""


def log_path(root: Path, sweep: str, name: str) -> Path:
    return root / ".logs" / sweep / f"{name}.log"


# ------------------------------------------------------------------------------------------ local
def _local_entry(job: dict, queue, log: str) -> None:
    """A spawned process: output to the run's log, progress to the driver's queue."""
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    import torch

    torch.set_num_threads(1)
    from concordctl.sweep.worker import run_in_place

    name = job["name"]
    try:
        out = run_in_place(job, lambda rec: queue.put((name, rec)))
        queue.put((name, {"state": "done", **out}))
    except KeyboardInterrupt:
        sys.exit(130)
    except BaseException as exc:  # the driver shows the first line; the log has the traceback
        traceback.print_exc()
        queue.put((name, {"state": "failed", "error": first_line(f"{type(exc).__name__}: {exc}")
                          if not isinstance(exc, ConcordError) else first_line(str(exc))}))
        sys.stdout.flush()
        sys.exit(1)


class LocalBackend:
    name = "local"

    def __init__(self, workers: int = 0):
        self.workers = workers or (os.cpu_count() or 1)

    def describe(self) -> str:
        return f"local, {self.workers} process{'es' if self.workers > 1 else ''} at once"

    def run(self, jobs: list[dict], events: Events, root: Path, sweep: str) -> None:
        import multiprocessing as mp
        import queue as queue_mod

        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        pending, running = list(jobs), {}
        attempts: dict[str, int] = {}
        last_error: dict[str, str] = {}

        def drain(timeout: float) -> None:
            try:
                name, rec = q.get(timeout=timeout)
            except queue_mod.Empty:
                return
            while True:
                if rec.get("state") == "failed":
                    last_error[name] = rec["error"]
                elif rec.get("state") == "done":
                    last_error[name] = "done"
                    events(name, rec)
                else:
                    events(name, rec)
                try:
                    name, rec = q.get_nowait()
                except queue_mod.Empty:
                    return

        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    job = pending.pop(0)
                    log = log_path(root, sweep, job["name"])
                    p = ctx.Process(target=_local_entry, args=(job, q, str(log)), name=f"sweep-{job['name']}")
                    p.start()
                    attempts[job["name"]] = attempts.get(job["name"], 0) + 1
                    running[job["name"]] = (p, job, log)
                drain(0.25)
                for name, (p, job, log) in list(running.items()):
                    if p.exitcode is None:
                        continue
                    p.join()
                    drain(0.05)
                    del running[name]
                    if p.exitcode == 0 and last_error.get(name) == "done":
                        continue
                    if p.exitcode < 0 and attempts[name] <= RETRIES:  # killed: start it again from its folder
                        pending.insert(0, job)
                        continue
                    err = last_error.get(name) if last_error.get(name) not in (None, "done") else (
                        f"killed by signal {-p.exitcode}" if p.exitcode < 0 else f"exit code {p.exitcode}")
                    events(name, {"state": "failed", "error": err, "log": str(log)})
        except KeyboardInterrupt:
            for p, _, _ in running.values():
                p.terminate()
            for p, _, _ in running.values():
                p.join(10)
                if p.exitcode is None:
                    p.kill()
            raise Interrupted() from None


# -------------------------------------------------------------------------------------------- ray
class Sink:
    """The driver's side of the transfers (a Ray actor on the driver's node): hands a worker the
    run folder as the driver has it, writes what the worker sends, and queues progress records."""

    def __init__(self, root: str, sweep: str, storage=None):
        self.root = Path(root)
        self.sweep = sweep
        self.storage = storage  # a concordctl.sweep.storage.Storage with --storage, else None
        self.events: list[tuple[str, dict]] = []

    def snapshot(self, name: str) -> dict:
        from concordctl.sweep.worker import read_files

        return read_files(self.root / name)

    def put(self, name: str, files: dict) -> int:
        from concordctl.sweep.worker import write_files

        n = write_files(self.root / name, files)
        self.events.append((name, {"received": n}))
        return n

    def stage(self, name: str) -> tuple[Optional[str], list[str]]:
        """--storage: upload the run folder as the driver has it; (transfer key, its files)."""
        from concordctl.sweep.worker import read_files

        files = read_files(self.root / name)
        if not files:
            return None, []
        return self.storage.put_files(f"{self.sweep}/{name}", files), sorted(files)

    def fetch(self, name: str, key: str, rels: list[str]) -> int:
        """--storage: copy a worker's transfer into the run folder (each file atomically,
        ``state.json`` last), then delete the transfer."""
        from concordctl.sweep.worker import write_files

        n = write_files(self.root / name, self.storage.get_files(key, rels))
        self.storage.delete_dir(key)
        self.events.append((name, {"received": n}))
        return n

    def progress(self, name: str, rec: dict) -> None:
        self.events.append((name, rec))

    def log(self, name: str, text: str) -> str:
        from concordctl.fileio import write_text

        path = log_path(self.root, self.sweep, name)
        write_text(path, text)
        return str(path)

    def poll(self) -> list:
        out, self.events = self.events, []
        return out


class _ActorFiles:
    """The sink actor seen through the worker's :class:`~concordctl.sweep.worker.FileSink` calls."""

    def __init__(self, actor):
        self.actor = actor

    def snapshot(self, name):
        return self.actor.snapshot.remote(name)

    def put(self, name, files):
        return self.actor.put.remote(name, files)


class _StagedFiles:
    """The same calls with ``--storage``: the files go through the storage, the sink is told."""

    def __init__(self, actor, storage, sweep: str):
        self.actor, self.storage, self.sweep = actor, storage, sweep

    def snapshot(self, name):
        key, rels = _await(self.actor.stage.remote(name))
        if key is None:
            return {}
        files = self.storage.get_files(key, rels)
        self.storage.delete_dir(key)
        return files

    def put(self, name, files):
        key = self.storage.put_files(f"{self.sweep}/{name}", files)
        return _await(self.actor.fetch.remote(name, key, sorted(files)))


def _await(ref):
    """An object's value, waited for without ``ray.get``: a task blocked in ``ray.get`` or ``ray.wait``
    gives its CPU back to the scheduler, which then starts another run on it (two runs on one core
    for the rest of their lives)."""
    fut = ref.future()
    while not fut.done():
        time.sleep(0.01)
    return fut.result()


def _ray_entry(job: dict, zoo, sink, storage, sweep: str) -> dict:
    """One run as a Ray task (the worker's side).  ``zoo``: the zoo file's bytes (through the object
    store), or with ``storage`` (a :class:`~concordctl.sweep.storage.Storage`) its key there."""
    import torch

    from concordctl.sweep.worker import run_through_sink

    torch.set_num_threads(1)
    name = job["name"]
    report = lambda rec: sink.progress.remote(name, rec)  # noqa: E731  (fire and forget)
    try:
        if storage is not None:
            return run_through_sink(job, storage.read(zoo), _StagedFiles(sink, storage, sweep), report)
        return run_through_sink(job, zoo, _ActorFiles(sink), report, call=_await)
    except Exception as exc:
        text = "".join(traceback.format_exception(exc))
        log = _await(sink.log.remote(name, f"{name} on {socket.gethostname()} (pid {os.getpid()})\n{text}"))
        raise ConcordError(f"{first_line(str(exc)) if isinstance(exc, ConcordError) else first_line(f'{type(exc).__name__}: {exc}')}"
                           f" [log: {log}]") from None


class RayBackend:
    name = "ray"

    def __init__(self, address: Optional[str] = None, storage=None, gpu: bool = False):
        """``storage``: an opened :class:`~concordctl.sweep.storage.Storage`, or None (the object store)."""
        self.address, self.storage, self.gpu = address, storage, gpu
        self.info = ""

    def describe(self) -> str:
        return f"ray ({self.info})"

    def start(self) -> None:
        import ray

        connect(self.address)
        res = ray.cluster_resources()
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        self.info = (f"{len(nodes)} node{'s' if len(nodes) != 1 else ''}, {res.get('CPU', 0):g} CPUs"
                     + (f", {res.get('GPU', 0):g} GPUs" if res.get("GPU") else "")
                     + (f", files through {self.storage.uri}" if self.storage is not None else ""))
        self.use_gpu = bool(self.gpu and res.get("GPU", 0) >= 1)

    def run(self, jobs: list[dict], events: Events, root: Path, sweep: str) -> None:
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = ray.get_runtime_context().get_node_id()
        sink = ray.remote(Sink).options(
            num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=here, soft=False),
        ).remote(str(Path(root).resolve()), sweep, self.storage)
        zoos: dict[str, object] = {}  # a zoo's object (its bytes), or its key on the storage
        opts = dict(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)
        if self.use_gpu:
            opts["num_gpus"] = 1
        task = ray.remote(_ray_entry).options(**opts)
        refs = {}
        storage = self.storage
        for job in jobs:
            zoo = job["config"]["stream"]["zoo"]
            if zoo not in zoos:
                try:
                    data = Path(zoo).read_bytes()
                except OSError as exc:
                    raise ConcordError(f"{zoo}: cannot read the zoo file ({exc.strerror})") from None
                if storage is None:
                    zoos[zoo] = ray.put(data)
                else:
                    zoos[zoo] = f"{sweep}/.zoos/{len(zoos)}-{Path(zoo).name}"
                    storage.write(zoos[zoo], data)
            refs[task.remote(job, zoos[zoo], sink, storage, sweep)] = job["name"]

        def pump() -> None:
            for name, rec in ray.get(sink.poll.remote()):
                events(name, rec)

        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0.5)
                pump()
                for ref in ready:
                    name = refs.pop(ref)
                    try:
                        out = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        msg = str(cause) if cause is not None else str(exc)
                        err, _, log = msg.partition(" [log: ")
                        events(name, {"state": "failed", "error": first_line(err), "log": log.rstrip("]") or None})
                        continue
                    except ray.exceptions.RayError as exc:  # the worker died more often than retried
                        events(name, {"state": "failed", "error": first_line(f"{type(exc).__name__}: {exc}")})
                        continue
                    pump()
                    if storage is not None:  # what killed attempts may have left there
                        storage.delete_dir(f"{sweep}/{name}")
                    events(name, {"state": "done", **out})
            if storage is not None:
                storage.delete_dir(f"{sweep}/.zoos")
        except KeyboardInterrupt:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise Interrupted() from None
