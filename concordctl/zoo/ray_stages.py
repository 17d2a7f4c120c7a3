"""``zoo build --backend ray``: the MEP and HSP population stages as Ray tasks.

A stage trains as one task because its members are one computation: the MEP bonus couples the
members at every update, and an HSP stage's candidate pairs share one batch of envs and one random
stream; split further, the records would no longer be those of a build in one process.  Each task
asks for one CPU per torch thread (one by default), so a two-stage build uses two CPUs of the
cluster, on whichever nodes Ray picks.

The task may run on a machine that does not see this one's disk.  Its training snapshot (written
after every checkpoint evaluation, see :func:`concordctl.zoo.ppo.train_population`) travels to a
small :class:`StageSink` actor and from there to this process, which writes it next to the zoo as a
local build would; the task starts from the sink's copy, so a task Ray retries after its worker died
continues from the last snapshot, and a rerun of an interrupted build continues from the file.  The
records come back as the task's result; this process alone writes the zoo.
"""

from __future__ import annotations

import copy
import importlib
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator, Optional

from concordctl.errors import ConcordError

RETRIES = 3  # a task whose worker dies (killed, out of memory, node lost) is started again this often


class StageSink:
    """The driver's side of the stages (a Ray actor): the latest snapshot of each stage, and the
    progress and snapshots not yet handed to the driver."""

    def __init__(self, snapshots: dict):
        self.snapshots = dict(snapshots)
        self.events: list = []
        self.new: dict = {}

    def snapshot(self, stage: str) -> Optional[bytes]:
        return self.snapshots.get(stage)

    def put_snapshot(self, stage: str, data: bytes) -> int:
        self.snapshots[stage] = self.new[stage] = data
        return len(data)

    def progress(self, stage: str, done: int, total: int, info: Optional[dict]) -> None:
        self.events.append((stage, done, total, info))

    def poll(self) -> tuple[list, dict]:
        out = (self.events, self.new)
        self.events, self.new = [], {}
        return out


def _wait(ref):
    """An object's value without ``ray.get``: a task blocked in ``ray.get`` hands its CPU back to the
    scheduler, which may then start another task on it."""
    fut = ref.future()
    while not fut.done():
        time.sleep(0.01)
    return fut.result()


def _stat(path: Path):
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_size, st.st_mtime_ns


def stage_task(target: str, kwargs: dict, threads: int, sink, stage: str):
    """One population stage (the worker's side): ``target`` (``module:function``) trained with a
    snapshot in a scratch folder, started from the sink's copy; every new snapshot is sent to the
    sink before training goes on.  Returns what the trainer returns (records, timing)."""
    import torch

    torch.set_num_threads(threads)
    module, name = target.rsplit(":", 1)
    fn = getattr(importlib.import_module(module), name)
    scratch = Path(tempfile.mkdtemp(prefix=f"concordctl-zoo-{stage}-"))
    try:
        snap = scratch / "resume.npz"
        data = _wait(sink.snapshot.remote(stage))
        if data is not None:
            snap.write_bytes(data)
        sent = [_stat(snap)]

        def progress(done, total, info=None):
            now = _stat(snap)
            if now is not None and now != sent[0]:
                _wait(sink.put_snapshot.remote(stage, snap.read_bytes()))
                sent[0] = now
            returns = (info or {}).get("train_return")
            sink.progress.remote(stage, done, total, None if returns is None else {"train_return": returns})

        return fn(**kwargs, progress=progress, snapshot=str(snap))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


class RayStages:
    """Population stages on Ray: ``with RayStages(address, threads) as r: for stage, trained in
    r.run(stages, progress): ...``.  Connects on entering (``address`` None: a Ray instance in this
    process, shut down on leaving); an address that does not answer is one :class:`ConcordError`."""

    def __init__(self, address: Optional[str], threads: int = 1):
        self.address, self.threads = address, threads
        self.started = False

    def __enter__(self) -> "RayStages":
        try:
            import ray
        except ImportError:
            raise ConcordError("--backend ray needs Ray: pip install 'concordctl[cluster]' (or pip install "
                               "'ray[default]')") from None
        from concordctl.cluster import connect

        self.started = not ray.is_initialized()
        connect(self.address)
        return self

    def describe(self) -> str:
        """The cluster: its live nodes and CPUs."""
        import ray

        nodes = [n for n in ray.nodes() if n.get("Alive")]
        cpus = ray.cluster_resources().get("CPU", 0)
        return f"{len(nodes)} node{'s' if len(nodes) != 1 else ''}, {cpus:g} CPUs"

    def __exit__(self, *exc) -> None:
        import ray

        if self.started:
            ray.shutdown()

    def run(self, stages: list, progress: Callable) -> Iterator[tuple]:
        """Start every stage at once; yield ``(stage, (records, timing))`` as each is done (the one
        that ends first first, so its records can be stored while the other trains on).
        ``progress(stage, done, total, info)`` is called as the tasks report; their snapshots are
        written to each stage's ``snapshot`` path as they arrive."""
        import ray

        from concordctl.fileio import write_atomic
        from concordctl.cluster import first_line

        by_name = {s.name: s for s in stages}
        finished: set[str] = set()
        start = {s.name: (s.snapshot.read_bytes() if s.snapshot.exists() else None) for s in stages}
        sink = ray.remote(StageSink).options(num_cpus=0).remote(start)
        task = ray.remote(stage_task).options(num_cpus=self.threads, max_retries=RETRIES, retry_exceptions=False)
        pending = {task.remote(s.target, s.kwargs, self.threads, sink, s.name): s for s in stages}

        def pump() -> None:
            events, snapshots = ray.get(sink.poll.remote())
            for name, data in snapshots.items():
                if name not in finished:  # a stored stage's snapshot is gone for good
                    write_atomic(by_name[name].snapshot, lambda tmp, data=data: tmp.write_bytes(data))
            for name, done, total, info in events:
                if name not in finished:
                    progress(by_name[name], done, total, info)

        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                pump()
                if not ready:
                    continue
                stage = pending.pop(ready[0])
                try:
                    # a copy: the arrays Ray hands back are read-only views of its object store,
                    # which is gone once Ray shuts down
                    trained = copy.deepcopy(ray.get(ready[0]))
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None) or exc
                    raise ConcordError(f"{stage.label} stage failed in its Ray task: "
                                       f"{first_line(f'{type(cause).__name__}: {cause}')}") from None
                except ray.exceptions.RayError as exc:  # the worker died more often than retried
                    raise ConcordError(f"{stage.label} stage's Ray task was lost: "
                                       f"{first_line(f'{type(exc).__name__}: {exc}')}") from None
                finished.add(stage.name)
                yield stage, trained
        finally:
            for ref in pending:  # Ctrl-C, an error, or a stage that failed: the others stop too
                ray.cancel(ref, force=True)
