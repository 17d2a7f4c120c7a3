"""``--storage``: the files of a Ray sweep travel through a filesystem instead of Ray's object store.

Any filesystem that :func:`pyarrow.fs.FileSystem.from_uri` opens will do: a plain folder path or
``file://`` (a folder every node mounts), ``s3://``, ``gs://``, ``hdfs://``.  It is a *staging*
area, not where the runs live: the run folders stay in the driver's ``results/`` (so resuming, the
report and ``train --resume`` work as without it), and only small messages pass through Ray.

Layout under the storage's folder::

    <sweep>/.zoos/<zoo file name>          the zoo of each stream, uploaded once by the driver
    <sweep>/<run>/<transfer>/<relpath>     one transfer (a teammate's new files, or the driver's
                                           copy of a run that a worker resumes); deleted once read

A worker writes a teammate's new files under a fresh ``<transfer>`` and then tells the driver's
sink, which reads them, writes each atomically into ``results/<run>/`` (``state.json`` last) and
deletes the transfer.  A worker killed half-way through an upload leaves a transfer nobody reads;
it is deleted with the run's folder on the storage when the run is done.
"""

from __future__ import annotations

import uuid
from typing import Optional

from concordctl.errors import ConcordError

ALLOWED = ("a folder path, or a URI that pyarrow.fs opens: file:///shared/folder, s3://bucket/prefix, "
           "gs://bucket/prefix, hdfs://namenode:8020/path")


class Storage:
    """A folder on a pyarrow filesystem, opened from its URI (picklable: a Ray task reopens it)."""

    def __init__(self, uri: str):
        self.uri = uri
        self._fs = None
        self._base = ""

    def __getstate__(self):
        return {"uri": self.uri}

    def __setstate__(self, state):
        self.__init__(state["uri"])

    @classmethod
    def open(cls, uri: str, what: str = "--storage") -> "Storage":
        """Open ``uri`` and check that files can be written, read and deleted there; a bad URI, a
        missing pyarrow or an unreachable filesystem is one :class:`ConcordError` naming ``what``."""
        import os

        if "://" not in uri:  # a plain path: pyarrow wants it absolute
            uri = os.path.abspath(os.path.expanduser(uri))
        s = cls(uri)
        try:
            s.fs
        except ImportError:
            raise ConcordError(f"{what} needs pyarrow: pip install 'concordctl[cluster]' (or pip install pyarrow)") \
                from None
        except Exception as exc:
            raise ConcordError(f"{what} {uri}: cannot open it ({_first_line(exc)}); allowed: {ALLOWED}") from None
        probe = f".probe-{uuid.uuid4().hex[:12]}"
        try:
            s.write(probe, b"concordctl")
            ok = s.read(probe) == b"concordctl"
            s.delete_file(probe)
        except Exception as exc:
            raise ConcordError(f"{what} {uri}: cannot write and read a file there ({_first_line(exc)})") from None
        if not ok:
            raise ConcordError(f"{what} {uri}: a file written there reads back differently")
        return s

    @property
    def fs(self):
        if self._fs is None:
            from pyarrow import fs

            self._fs, base = fs.FileSystem.from_uri(self.uri)
            self._base = base.rstrip("/")
            self._fs.create_dir(self._base, recursive=True)
        return self._fs

    def path(self, key: str) -> str:
        fs = self.fs  # opens it, which sets the base
        del fs
        return f"{self._base}/{key}" if self._base else key

    def write(self, key: str, data: bytes) -> None:
        path = self.path(key)
        parent = path.rpartition("/")[0]
        if parent:
            self.fs.create_dir(parent, recursive=True)
        with self.fs.open_output_stream(path) as f:
            f.write(data)

    def read(self, key: str) -> bytes:
        with self.fs.open_input_stream(self.path(key)) as f:
            return f.read()

    def delete_file(self, key: str) -> None:
        self.fs.delete_file(self.path(key))

    def delete_dir(self, key: str) -> None:
        """Delete a folder and what it holds (a clean-up: a folder that is not there, or that cannot
        be deleted, is no error; what is left is only staging)."""
        from pyarrow import fs

        try:
            if self.fs.get_file_info(self.path(key)).type != fs.FileType.NotFound:
                self.fs.delete_dir(self.path(key))
        except OSError:
            pass

    # ------------------------------------------------------------------ transfers of run files
    def put_files(self, prefix: str, files: dict[str, bytes]) -> str:
        """Upload ``files`` ({relpath: bytes}) as a new transfer under ``prefix``; returns its key."""
        key = f"{prefix}/{uuid.uuid4().hex[:16]}"
        for rel, data in files.items():
            self.write(f"{key}/{rel}", data)
        return key

    def get_files(self, key: str, rels: list[str]) -> dict[str, bytes]:
        return {rel: self.read(f"{key}/{rel}") for rel in rels}


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def open_storage(uri: Optional[str]) -> Optional[Storage]:
    return None if uri is None else Storage.open(uri)
