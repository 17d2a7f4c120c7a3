"""A build stage in a process of its own, so ``zoo build`` can train its MEP and HSP populations at
once on two cores.

The child process runs one of the population trainers (an importable function of this package,
called with plain arguments) and sends its progress and its result back over a
``multiprocessing`` queue.  The result travels between two processes of the same build and is
never written anywhere; the zoo file is written by the parent only, so there is still a single
writer.  Each trainer seeds itself, so a stage gives the same records in a child as it does in
the parent process.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import queue as queue_mod
import traceback
from typing import Any, Callable

from concordctl.errors import ConcordError


def _run(q, target: str, kwargs: dict, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)
    module, name = target.rsplit(":", 1)
    fn = getattr(importlib.import_module(module), name)
    parent = os.getppid()

    def progress(done, total, info=None):
        if os.getppid() != parent:  # the build was killed: do not train on as an orphan
            os._exit(1)
        q.put(("progress", done, total))

    try:
        out = fn(**kwargs, progress=progress)
    except BaseException as exc:  # reported to the parent, which raises it as a build error
        q.put(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        return
    q.put(("done", out))


class StageProcess:
    """``target`` (``"module:function"``) run with ``kwargs`` in a spawned process.

    ``poll()`` hands queued progress to ``on_progress(done, total)`` without waiting (it never
    raises); ``result()`` waits for the stage to end and returns what the function returned, or
    raises :class:`ConcordError` with the child's error (or its exit code, if it died without one)."""

    def __init__(self, label: str, target: str, kwargs: dict, threads: int,
                 on_progress: Callable[[int, int], None] | None = None):
        self.label, self.on_progress = label, on_progress
        ctx = mp.get_context("spawn")  # a clean interpreter: no torch threads or locks inherited
        self.q = ctx.Queue()
        self.proc = ctx.Process(target=_run, args=(self.q, target, kwargs, threads), daemon=True,
                                name=f"concordctl-{label}")
        self.proc.start()
        self._out: Any = None
        self._finished = False
        self._error: str | None = None

    def _handle(self, msg) -> None:
        kind = msg[0]
        if kind == "progress":
            if self.on_progress is not None:
                self.on_progress(msg[1], msg[2])
        elif kind == "done":
            self._out, self._finished = msg[1], True
        else:  # kept for result(), so the parent's own stage is not cut short by the child's failure
            self._error, self._finished = f"{msg[1]}\n{msg[2]}", True

    def poll(self) -> None:
        while not self._finished:
            try:
                msg = self.q.get_nowait()
            except queue_mod.Empty:
                return
            self._handle(msg)

    def result(self) -> Any:
        while not self._finished:
            try:
                msg = self.q.get(timeout=1.0)
            except queue_mod.Empty:
                if not self.proc.is_alive():
                    try:  # the last messages may still be in the pipe
                        msg = self.q.get(timeout=1.0)
                    except queue_mod.Empty:
                        raise ConcordError(f"{self.label} stage's worker process ended (exit code "
                                           f"{self.proc.exitcode}) without a result") from None
                else:
                    continue
            self._handle(msg)
        self.proc.join(timeout=30)
        if self._error is not None:
            raise ConcordError(f"{self.label} stage failed in its worker process: {self._error}")
        return self._out

    def stop(self) -> None:
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=10)
