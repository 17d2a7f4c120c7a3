"""One writer at a time: a lock file beside what is written (a zoo, a run folder).

The lock file holds the holder's process id in decimal.  The holder also keeps an ``flock`` on it,
which the kernel drops when the process dies however it dies, so a lock left by a killed process
(``kill -9``, out of memory) is recovered by the next writer instead of blocking every later one.
A lock whose file names a live process but carries no ``flock`` (a writer that follows only the
older exclusive-create protocol of ``docs/zoo-format.md``) still refuses a second writer.

    with acquire(lock_path, target, "this zoo") as lock:
        ...               # lock.stale_pid: the dead holder whose lock was taken over, or None
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from concordctl.errors import ConcordError


class LockHeld(ConcordError):
    """Another live process holds the lock; the message names the target, the lock file and the pid."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def _read_pid(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 32).decode("ascii", "replace").strip()
        return int(text) if text.isdigit() and int(text) > 0 else None
    except (OSError, ValueError):
        return None


class FileLock:
    """A held lock; :meth:`release` (or the end of a ``with`` block) removes the lock file."""

    def __init__(self, path: Path, fd: int, stale_pid: int | None):
        self.path, self._fd, self.stale_pid = path, fd, stale_pid

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            try:
                if os.path.samestat(os.fstat(self._fd), os.stat(self.path)):
                    os.unlink(self.path)
            except OSError:
                pass
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "FileLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def acquire(lock_path: str | Path, target: str | Path, what: str) -> FileLock:
    """Take the lock at ``lock_path`` for writing ``target`` (``what`` says what it is, for the
    message), or raise :class:`LockHeld` at once with the holder's pid."""
    lock_path = Path(lock_path)
    for _ in range(8):
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ConcordError(f"{target}: cannot create the lock file {lock_path} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            pid = _read_pid(fd)
            os.close(fd)
            raise _held(lock_path, target, what, pid) from None
        try:  # the file may have been removed (released) between open and flock: start again
            same = os.path.samestat(os.fstat(fd), os.stat(lock_path))
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        pid = _read_pid(fd)
        if pid is not None and pid != os.getpid() and _alive(pid):
            os.close(fd)
            raise _held(lock_path, target, what, pid)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, str(os.getpid()).encode("ascii"))
        return FileLock(lock_path, fd, pid if pid is not None and pid != os.getpid() else None)
    raise ConcordError(f"{target}: the lock file {lock_path} keeps changing; is another process starting and "
                       "stopping writers?")


def _held(lock_path: Path, target, what: str, pid: int | None) -> LockHeld:
    who = f"pid {pid}" if pid is not None else "pid ?"
    return LockHeld(f"{target}: another process is writing {what} (lock file {lock_path}, {who}); wait for it to "
                    "finish, or if no such process is running, delete the lock file")
