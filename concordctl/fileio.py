"""Atomic writes: a temporary file in the same folder, then ``os.replace`` (nothing half-written)."""

from __future__ import annotations

import os
from pathlib import Path
import json
import tempfile
from typing import Any, Callable

from concordctl.errors import ConcordError


def write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    On any failure (a full disk, a file-size limit, an interruption) the temporary file is removed
    and ``path`` is left as it was; an ``OSError`` becomes one :class:`ConcordError` naming ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise ConcordError(f"{path}: cannot write ({_reason(exc)}); the previous file, if any, is unchanged") from None
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
    return path


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or exc.__class__.__name__


def ensure_writable_dir(path: str | Path, what: str, _target: Path | None = None) -> Path:
    """Check, before any work, that the folder ``path`` exists or can be created and that files
    can be written in it; ``what`` names it in the error (e.g. ``"--out"``).  Creates nothing: the
    nearest existing ancestor is probed with an unnamed temporary file."""
    path = Path(path)
    shown = _target if _target is not None else path
    probe = path
    while not probe.exists() and not probe.is_symlink():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.is_symlink() and not probe.exists():
        raise ConcordError(f"{what} {shown}: {probe} is a dangling symbolic link")
    if not probe.is_dir():
        where = "is a file" if probe == shown else f"cannot be created: {probe} is a file, not a folder"
        raise ConcordError(f"{what} {shown}: {where}; choose a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise ConcordError(f"{what} {shown}: cannot write in {probe} ({_reason(exc)})") from None
    return path


def ensure_writable_file(path: str | Path, what: str) -> Path:
    """The same check for a file to be written at ``path``: its folder is writable and ``path``
    itself is not a folder."""
    path = Path(path)
    if path.is_dir():
        raise ConcordError(f"{what} {path}: is a folder; name a file")
    ensure_writable_dir(path.parent, what, _target=path)
    return path


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def save_figure(fig, path: Path, dpi: int = 110) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    try:
        fig.tight_layout()
        return write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    finally:
        plt.close(fig)


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(data, indent=1) + "\n")
