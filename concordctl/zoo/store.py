"""The HDF5 zoo: teammate policies and trajectory sets with their provenance.

Format (schema version 1, see ``docs/zoo-format.md``)::

    /                          attrs: format = "concordctl-zoo", schema_version = 1
    /policies/<key>            attrs: node = "policy", id, architecture (JSON), encoding,
                               provenance (JSON), stats (JSON), sha256; datasets params/<name>
    /trajectories/<key>        attrs: node = "trajectories", id, provenance (JSON), sha256;
                               datasets <name> (numbers, or UTF-8 strings such as JSON states)

where ``<key>`` is the id with ``/`` written as ``|`` (one flat group per entry).

Ids are readable paths such as ``coordination_ring/mep-3/final``.  Reading runs no code from the
file: architectures come from :data:`concordctl.zoo.policies.ARCHITECTURES`, and each entry's
sha256 (over its arrays and records) is checked, so a corrupt or tampered entry is refused.
Writing goes to a temporary copy that replaces the file only when the writer finishes, under a
lock file that refuses a second writer.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from concordctl.errors import ConcordError

FORMAT = "concordctl-zoo"
SCHEMA_VERSION = 1
KINDS = ("sp", "mep", "hsp", "bc", "scripted", "imported", "dop")
# Overcooked populations: init / mid / final; combat DOP teams: poor / medium / expert (P, M, E)
CHECKPOINTS = ("init", "mid", "final", "poor", "medium", "expert")
ENCODINGS = ("lossless", "lossless20", "smac")  # smac: the combat simulator's SMAC unit observation
_ID = re.compile(r"^[A-Za-z0-9_.+-]+(/[A-Za-z0-9_.+-]+)*$")


class ZooError(ConcordError):
    """A zoo file that cannot be read or written as asked; the message names the file."""


def _h5py():
    import h5py

    return h5py


def check_id(entry_id: str) -> str:
    if not isinstance(entry_id, str) or not _ID.fullmatch(entry_id) or any(p in (".", "..") for p in entry_id.split("/")):
        raise ZooError(f"invalid zoo id {entry_id!r}: use path segments of letters, digits and _ . + - "
                       "separated by '/', e.g. coordination_ring/mep-3/final")
    return entry_id


def _key(root: str, entry_id: str) -> str:
    return f"{root}/{check_id(entry_id).replace('/', '|')}"


def _digest(records: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(records, sort_keys=True).encode())
    for name in sorted(arrays):
        a = np.asarray(arrays[name])
        h.update(name.encode())
        h.update(("str" if a.dtype.kind in "OSU" else str(a.dtype)).encode() + str(a.shape).encode())
        if a.dtype.kind in "OSU":
            h.update(json.dumps([str(x) for x in a.reshape(-1)]).encode())
        else:
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@dataclass
class PolicyRecord:
    """A stored teammate: architecture record, weights, observation encoding, provenance, statistics."""

    id: str
    architecture: dict[str, Any]
    encoding: str
    params: dict[str, np.ndarray]
    provenance: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.provenance.get("kind", "")

    @property
    def layout(self) -> str:
        return self.provenance.get("layout", "")

    @property
    def checkpoint(self) -> str | None:
        return self.provenance.get("checkpoint")

    def records(self) -> dict[str, Any]:
        return {"id": self.id, "architecture": self.architecture, "encoding": self.encoding,
                "provenance": self.provenance, "stats": self.stats}

    def validate(self) -> None:
        check_id(self.id)
        where = f"policy {self.id}"
        if self.encoding not in ENCODINGS:
            raise ZooError(f"{where}: encoding {self.encoding!r} is not one of {', '.join(ENCODINGS)}")
        if self.kind not in KINDS:
            raise ZooError(f"{where}: provenance kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if not self.layout:
            raise ZooError(f"{where}: provenance needs the 'layout' it plays")
        if self.checkpoint is not None and self.checkpoint not in CHECKPOINTS:
            raise ZooError(f"{where}: checkpoint {self.checkpoint!r} is not one of {', '.join(CHECKPOINTS)}")
        from concordctl.zoo.play import PlayRules
        from concordctl.zoo.policies import build, load_arrays

        PlayRules.from_dict(self.provenance.get("play"), where)  # play-time rules, if any, are well formed
        load_arrays(build(self.architecture, where), self.params, where)

    def network(self):
        """The policy network, built from the registry and filled with the stored weights."""
        from concordctl.zoo.policies import build, load_arrays

        where = f"policy {self.id}"
        return load_arrays(build(self.architecture, where), self.params, where).eval()


@dataclass
class TrajectorySet:
    """Recorded play (the imported human trials, rollouts): named arrays with their provenance."""

    id: str
    arrays: dict[str, np.ndarray]
    provenance: dict[str, Any] = field(default_factory=dict)

    def records(self) -> dict[str, Any]:
        return {"id": self.id, "provenance": self.provenance}


def _open_error(path: Path, exc: Exception) -> ZooError:
    return ZooError(f"{path}: not a readable zoo file ({exc.__class__.__name__}: {exc}); it may be truncated "
                    "or not HDF5")


class Zoo:
    """Read access to a zoo file (``Zoo(path)``; use as a context manager or call ``close``)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise ZooError(f"{self.path}: zoo file not found (build one with `concordctl zoo build`)")
        h5py = _h5py()
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as exc:
            raise _open_error(self.path, exc) from None
        self._check_header()

    def _check_header(self) -> None:
        attrs = self._f.attrs
        if attrs.get("format") != FORMAT:
            self.close()
            raise ZooError(f"{self.path}: not a concordctl zoo (attribute 'format' is {attrs.get('format')!r})")
        version = int(attrs.get("schema_version", -1))
        if version > SCHEMA_VERSION:
            self.close()
            raise ZooError(f"{self.path}: written with zoo schema version {version}, newer than this concordctl "
                           f"reads ({SCHEMA_VERSION}); upgrade concordctl")
        if version < 1:
            self.close()
            raise ZooError(f"{self.path}: zoo schema version {version} is not valid")

    def close(self) -> None:
        if getattr(self, "_f", None) is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "Zoo":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _nodes(self, root: str, node: str) -> Iterator[Any]:
        if root not in self._f:
            return
        yield from (g for g in self._f[root].values() if g.attrs.get("node") == node)

    def ids(self) -> list[str]:
        """Policy ids, in id order."""
        return sorted(str(g.attrs["id"]) for g in self._nodes("policies", "policy"))

    def trajectory_ids(self) -> list[str]:
        return sorted(str(g.attrs["id"]) for g in self._nodes("trajectories", "trajectories"))

    def __contains__(self, entry_id: str) -> bool:
        try:
            key = _key("policies", entry_id)
        except ZooError:
            return False
        return key in self._f and self._f[key].attrs.get("node") == "policy"

    def summary(self, entry_id: str) -> dict[str, Any]:
        """The records of a policy without its weights (cheap; for listings)."""
        g = self._group("policies", entry_id, "policy")
        try:
            return {"id": entry_id, "architecture": json.loads(g.attrs["architecture"]),
                    "encoding": str(g.attrs["encoding"]), "provenance": json.loads(g.attrs["provenance"]),
                    "stats": json.loads(g.attrs["stats"]), "n_params": int(sum(d.size for d in g["params"].values()))}
        except (KeyError, ValueError, TypeError) as exc:
            raise ZooError(f"{self.path}: policy {entry_id}: damaged records ({exc})") from None

    def _group(self, root: str, entry_id: str, node: str):
        key = _key(root, entry_id)
        if key not in self._f or self._f[key].attrs.get("node") != node:
            known = self.ids() if node == "policy" else self.trajectory_ids()
            hint = f"; the zoo holds {len(known)}: {', '.join(known[:8])}{' ...' if len(known) > 8 else ''}"
            raise ZooError(f"{self.path}: no {'policy' if node == 'policy' else 'trajectory set'} {entry_id!r}{hint}")
        return self._f[key]

    def policy(self, entry_id: str) -> PolicyRecord:
        """A policy with its weights, checked: digest, architecture class, array names and shapes."""
        g = self._group("policies", entry_id, "policy")
        where = f"{self.path}: policy {entry_id}"
        try:
            rec = PolicyRecord(id=entry_id, architecture=json.loads(g.attrs["architecture"]),
                               encoding=str(g.attrs["encoding"]), provenance=json.loads(g.attrs["provenance"]),
                               stats=json.loads(g.attrs["stats"]),
                               params={k: np.asarray(d[()]) for k, d in g["params"].items()})
            stored = str(g.attrs["sha256"])
        except (KeyError, ValueError, TypeError, OSError) as exc:
            raise ZooError(f"{where}: damaged entry ({exc.__class__.__name__}: {exc})") from None
        if _digest(rec.records(), rec.params) != stored:
            raise ZooError(f"{where}: checksum mismatch; the entry is corrupt or was modified outside concordctl")
        try:
            rec.validate()
        except ConcordError as exc:
            raise ZooError(f"{self.path}: {exc}") from None
        return rec

    def trajectories(self, entry_id: str) -> TrajectorySet:
        g = self._group("trajectories", entry_id, "trajectories")
        where = f"{self.path}: trajectory set {entry_id}"
        try:
            arrays = {}
            for k, d in g.items():
                a = d[()]
                if d.attrs.get("text", False):
                    a = np.array([x.decode("utf-8") for x in np.asarray(a).reshape(-1)], dtype=object).reshape(a.shape)
                arrays[k] = a
            ts = TrajectorySet(entry_id, arrays, json.loads(g.attrs["provenance"]))
            stored = str(g.attrs["sha256"])
        except (KeyError, ValueError, TypeError, OSError) as exc:
            raise ZooError(f"{where}: damaged entry ({exc.__class__.__name__}: {exc})") from None
        if _digest(ts.records(), ts.arrays) != stored:
            raise ZooError(f"{where}: checksum mismatch; the entry is corrupt or was modified outside concordctl")
        return ts


class ZooWriter:
    """Changes to a zoo, applied all at once: ``with ZooWriter(path) as w: w.put(record)``.

    The writer works on a temporary copy next to the file and renames it over the file only when
    the ``with`` block ends without an error; a crash or an interruption leaves the old file as it
    was.  A lock file (``<zoo>.lock``) makes a second writer fail at once instead of interleaving.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.lock = self.path.with_name(self.path.name + ".lock")
        self.tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self._f = None

    def __enter__(self) -> "ZooWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            holder = self.lock.read_text().strip() if self.lock.exists() else "?"
            raise ZooError(f"{self.path}: another process is writing this zoo (lock file {self.lock}, pid {holder}); "
                           "if none is, delete the lock file") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        try:
            h5py = _h5py()
            self._f = h5py.File(self.tmp, "w")
            self._f.attrs["format"] = FORMAT
            self._f.attrs["schema_version"] = SCHEMA_VERSION
            if self.path.exists():
                with Zoo(self.path) as old:  # refuses a file it cannot read; copying repacks the file
                    for name in old._f:
                        old._f.copy(old._f[name], self._f, name=name)
        except BaseException:
            self._cleanup()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self._f is not None:
                self._f.flush()
                self._f.close()
                self._f = None
            if exc_type is None:
                with open(self.tmp, "rb") as fh:
                    os.fsync(fh.fileno())
                os.replace(self.tmp, self.path)
                try:  # make the rename itself durable
                    dfd = os.open(self.path.parent, os.O_RDONLY)
                    try:
                        os.fsync(dfd)
                    finally:
                        os.close(dfd)
                except OSError:
                    pass
        finally:
            self._cleanup()

    def _cleanup(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            finally:
                self._f = None
        if self.tmp.exists():
            self.tmp.unlink()
        if self.lock.exists():
            self.lock.unlink()

    def _replace_group(self, root: str, entry_id: str):
        key = _key(root, entry_id)
        if key in self._f:
            del self._f[key]
        return self._f.require_group(key)

    def put(self, rec: PolicyRecord) -> None:
        """Add or replace a policy (checked in full before the entry it replaces is touched)."""
        try:
            rec.validate()
            texts = {k: json.dumps(getattr(rec, k), sort_keys=True) for k in ("architecture", "provenance", "stats")}
            digest = _digest(json.loads(json.dumps(rec.records(), sort_keys=True)), rec.params)
        except ConcordError as exc:
            raise ZooError(f"{self.path}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ZooError(f"{self.path}: policy {rec.id}: records must be plain JSON ({exc})") from None
        g = self._replace_group("policies", rec.id)
        g.attrs["node"] = "policy"
        g.attrs["id"] = rec.id
        g.attrs["encoding"] = rec.encoding
        for k, text in texts.items():
            g.attrs[k] = text
        params = g.create_group("params")
        for name, arr in rec.params.items():
            params.create_dataset(name, data=np.asarray(arr))
        g.attrs["sha256"] = digest

    def put_trajectories(self, ts: TrajectorySet) -> None:
        """Add or replace a trajectory set (checked in full before the entry it replaces is touched)."""
        check_id(ts.id)
        for name, arr in ts.arrays.items():
            if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.+-]+", name):
                raise ZooError(f"{self.path}: trajectory set {ts.id}: array name {name!r} must be letters, digits "
                               "and _ . + - (no '/')")
            a = np.asarray(arr)
            if a.dtype.kind in "OU" and any("\x00" in str(x) for x in a.reshape(-1)):
                raise ZooError(f"{self.path}: trajectory set {ts.id}: text array {name!r} contains a NUL character")
        try:
            digest = _digest(json.loads(json.dumps(ts.records(), sort_keys=True)), ts.arrays)
            provenance = json.dumps(ts.provenance, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise ZooError(f"{self.path}: trajectory set {ts.id}: records must be plain JSON ({exc})") from None
        g = self._replace_group("trajectories", ts.id)
        g.attrs["node"] = "trajectories"
        g.attrs["id"] = ts.id
        g.attrs["provenance"] = provenance
        for name, arr in ts.arrays.items():
            a = np.asarray(arr)
            if a.dtype.kind in "OU":  # UTF-8 bytes of fixed width, compressed (JSON states repeat a lot)
                raw = np.array([str(x).encode("utf-8") for x in a.reshape(-1)], dtype=bytes).reshape(a.shape)
                g.create_dataset(name, data=raw, compression="gzip" if raw.size > 16 else None)
                g[name].attrs["text"] = True
            else:
                g.create_dataset(name, data=a, compression="gzip" if a.size > 4096 else None)
        g.attrs["sha256"] = digest

    def remove(self, entry_id: str) -> None:
        key, tkey = _key("policies", entry_id), _key("trajectories", entry_id)
        if key in self._f and self._f[key].attrs.get("node") == "policy":
            del self._f[key]
        elif tkey in self._f and self._f[tkey].attrs.get("node") == "trajectories":
            del self._f[tkey]
        else:
            raise ZooError(f"{self.path}: no policy or trajectory set {entry_id!r} to remove")
