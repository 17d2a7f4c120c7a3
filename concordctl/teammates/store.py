"""The HDF5 zoo: teammate policies and trajectory sets with their provenance.

Format (schema version 1, see ``docs/zoo-format.md``)::

    /                          attrs: format = "concordctl-zoo", schema_version = 1
    /policies/<key>            attrs: node = "policy", id, architecture (JSON), encoding,
                               provenance (JSON), stats (JSON), sha256; datasets params/<name>
    /trajectories/<key>        attrs: node = "trajectories", id, provenance (JSON), sha256;
                               datasets <name> (numbers, or UTF-8 strings such as JSON states)

where ``<key>`` is the id with ``/`` written as ``|`` (one flat group per entry).

Ids are readable paths such as ``coordination_ring/mep-3/final``.  Reading runs no code from the
file: architectures come from :data:`concordctl.teammates.policies.ARCHITECTURES`, and each entry's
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
        from concordctl.teammates.play import PlayRules
        from concordctl.teammates.policies import build, load_arrays

        PlayRules.from_dict(self.provenance.get("play"), where)  # play-time rules, if any, are well formed
        load_arrays(build(self.architecture, where), self.params, where)

    def network(self):
        """The policy network, built from the registry and filled with the stored weights."""
        from concordctl.teammates.policies import build, load_arrays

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


MAX_TRAJECTORY_BYTES = 8 << 30  # what one trajectory set may declare (the 2019 trials are ~0.3 GB)
_STRING_ATTRS = ("format", "node", "id", "architecture", "encoding", "provenance", "stats", "sha256")


def _attr_type(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    return type(value).__name__


def _h5_kind(obj: Any) -> str:
    return type(obj).__name__.lower()


def _json_object(g, attr: str, where: str) -> dict:
    value = json.loads(g.attrs[attr])
    if not isinstance(value, dict):
        raise ZooError(f"{where}: attribute {attr!r} must hold a JSON object, not {type(value).__name__}")
    return value


def _open_error(path: Path, exc: Exception) -> ZooError:
    return ZooError(f"{path}: not a readable zoo file ({exc.__class__.__name__}: {exc}); it may be truncated "
                    "or not HDF5")


class Zoo:
    """Read access to a zoo file (``Zoo(path)``; use as a context manager or call ``close``)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._f = None
        if self.path.is_dir():
            raise ZooError(f"{self.path}: is a folder, not a zoo file")
        if not self.path.is_file():
            raise ZooError(f"{self.path}: zoo file not found (build one with `concordctl zoo build`)")
        if self.path.stat().st_size == 0:
            raise ZooError(f"{self.path}: empty file, not a zoo (build one with `concordctl zoo build`)")
        h5py = _h5py()
        try:
            self._f = h5py.File(self.path, "r")
        except (OSError, RuntimeError, ValueError) as exc:
            raise _open_error(self.path, exc) from None
        try:
            self._check_header()
            self._check_structure()
        except BaseException:
            self.close()
            raise

    def _check_header(self) -> None:
        fmt = self._attr(self._f, "format", "/")
        if fmt != FORMAT:
            raise ZooError(f"{self.path}: not a concordctl zoo (attribute 'format' is {fmt!r})")
        version = self._attr(self._f, "schema_version", "/", required=False, default=-1)
        if not isinstance(version, (int, np.integer)) or isinstance(version, (bool, np.bool_)):
            raise ZooError(f"{self.path}: root attribute 'schema_version' must be an integer, not "
                           f"{_attr_type(version)}")
        version = int(version)
        if version > SCHEMA_VERSION:
            raise ZooError(f"{self.path}: written with zoo schema version {version}, newer than this concordctl "
                           f"reads ({SCHEMA_VERSION}); upgrade concordctl")
        if version < 1:
            raise ZooError(f"{self.path}: zoo schema version {version} is not valid")

    def _attr(self, obj, name: str, where: str, required: bool = True, default: Any = None) -> Any:
        """An attribute, or one error naming the file and the HDF5 path when it cannot be read;
        ``format`` and the string attributes of an entry must be strings."""
        try:
            if name not in obj.attrs:
                if required:
                    raise ZooError(f"{self.path}: {where}: attribute {name!r} is missing")
                return default
            value = obj.attrs[name]
        except ZooError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise ZooError(f"{self.path}: {where}: attribute {name!r} cannot be read ({exc})") from None
        if name in _STRING_ATTRS and not isinstance(value, str):
            raise ZooError(f"{self.path}: {where}: attribute {name!r} must be a string, not {_attr_type(value)}")
        return value

    def _children(self, group, where: str) -> list[tuple[str, str, Any]]:
        """``(name, HDF5 path, object)`` of a group's members; every one must be a hard link (a zoo
        holds no soft or external links, so a dangling or looping link is refused here)."""
        h5py = _h5py()
        out = []
        try:
            names = list(group.keys())
            for name in names:
                path = f"{where.rstrip('/')}/{name}"
                link = group.get(name, getlink=True)
                if not isinstance(link, h5py.HardLink):
                    kind = {h5py.SoftLink: "a soft link", h5py.ExternalLink: "an external link"}.get(type(link), "a link")
                    raise ZooError(f"{self.path}: {path} is {kind}; a zoo holds no links")
                out.append((name, path, group[name]))
        except ZooError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise ZooError(f"{self.path}: {where}: cannot be read ({exc})") from None
        return out

    def _check_structure(self) -> None:
        """The file's layout and the type of every attribute an entry needs, before anything uses
        them (no array is read): ``/policies`` and ``/trajectories`` are groups of entry groups,
        each with its string attributes, an ``id`` matching its key, and datasets of numbers (or
        fixed-width text in a trajectory set) whose declared size is bounded."""
        h5py = _h5py()
        for name, path, obj in self._children(self._f, "/"):
            if name in ("policies", "trajectories") and not isinstance(obj, h5py.Group):
                raise ZooError(f"{self.path}: {path} must be a group, not a {_h5_kind(obj)}")
        for root, node in (("policies", "policy"), ("trajectories", "trajectories")):
            if root not in self._f:
                continue
            for key, path, g in self._children(self._f[root], f"/{root}"):
                if not isinstance(g, h5py.Group):
                    raise ZooError(f"{self.path}: {path} must be a group (one per entry), not a {_h5_kind(g)}")
                if self._attr(g, "node", path) != node:
                    raise ZooError(f"{self.path}: {path}: attribute 'node' is {self._attr(g, 'node', path)!r}, "
                                   f"expected {node!r}")
                entry_id = self._attr(g, "id", path)
                try:
                    check_id(entry_id)
                except ZooError as exc:
                    raise ZooError(f"{self.path}: {path}: attribute 'id': {exc}") from None
                if entry_id.replace("/", "|") != key:
                    raise ZooError(f"{self.path}: {path}: attribute 'id' is {entry_id!r}, which belongs under "
                                   f"/{root}/{entry_id.replace('/', '|')}")
                names = ("architecture", "encoding", "provenance", "stats", "sha256") if node == "policy" \
                    else ("provenance", "sha256")
                for attr in names:
                    self._attr(g, attr, path)
                if node == "policy":
                    members = self._children(g, path)
                    extra = [p for n, p, _ in members if n != "params"]
                    if extra:
                        raise ZooError(f"{self.path}: {extra[0]}: unexpected member of a policy entry (only params/)")
                    if not members or not isinstance(members[0][2], h5py.Group):
                        raise ZooError(f"{self.path}: {path}/params must be a group of datasets")
                    for _, dpath, d in self._children(members[0][2], f"{path}/params"):
                        self._check_dataset(d, dpath, "biuf")
                else:
                    total = 0
                    for _, dpath, d in self._children(g, path):
                        total += self._check_dataset(d, dpath, "biufS")
                        text = self._attr(d, "text", dpath, required=False, default=False)
                        if not isinstance(text, (bool, np.bool_)):
                            raise ZooError(f"{self.path}: {dpath}: attribute 'text' must be a boolean, not "
                                           f"{_attr_type(text)}")
                    if total > MAX_TRAJECTORY_BYTES:
                        raise ZooError(f"{self.path}: {path}: its datasets declare {total:,} bytes; allowed: at "
                                       f"most {MAX_TRAJECTORY_BYTES:,}")

    def _check_dataset(self, d, where: str, kinds: str) -> int:
        """A dataset of plain numbers (``kinds`` of numpy dtype kinds); returns its declared bytes."""
        h5py = _h5py()
        if not isinstance(d, h5py.Dataset):
            raise ZooError(f"{self.path}: {where} must be a dataset, not a {_h5_kind(d)}")
        try:
            dt, shape = d.dtype, d.shape
        except (OSError, RuntimeError, TypeError, ValueError) as exc:
            raise ZooError(f"{self.path}: {where}: its type cannot be read ({exc})") from None
        if shape is None or dt.kind not in kinds or dt.fields is not None or h5py.check_vlen_dtype(dt) is not None \
                or dt.subdtype is not None:
            allowed = "numbers or fixed-width text" if "S" in kinds else "numbers (float, integer, bool)"
            raise ZooError(f"{self.path}: {where}: dataset type {dt} is not allowed; allowed: {allowed}")
        return int(np.prod(shape, dtype=object)) * dt.itemsize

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
        where = f"{self.path}: policy {entry_id}"
        try:
            return {"id": entry_id, "architecture": _json_object(g, "architecture", where),
                    "encoding": str(g.attrs["encoding"]), "provenance": _json_object(g, "provenance", where),
                    "stats": _json_object(g, "stats", where),
                    "n_params": int(sum(d.size for d in g["params"].values()))}
        except (KeyError, ValueError, TypeError, RecursionError) as exc:
            raise ZooError(f"{where}: damaged records ({exc})") from None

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
            architecture = _json_object(g, "architecture", where)
        except (KeyError, ValueError, TypeError, OSError, RecursionError) as exc:
            raise ZooError(f"{where}: damaged entry ({exc.__class__.__name__}: {exc})") from None
        self._check_declared_params(g, architecture, where)  # before any array is read
        try:
            rec = PolicyRecord(id=entry_id, architecture=architecture,
                               encoding=str(g.attrs["encoding"]), provenance=_json_object(g, "provenance", where),
                               stats=_json_object(g, "stats", where),
                               params={k: np.asarray(d[()]) for k, d in g["params"].items()})
            stored = str(g.attrs["sha256"])
        except (KeyError, ValueError, TypeError, OSError, RecursionError) as exc:
            raise ZooError(f"{where}: damaged entry ({exc.__class__.__name__}: {exc})") from None
        if _digest(rec.records(), rec.params) != stored:
            raise ZooError(f"{where}: checksum mismatch; the entry is corrupt or was modified outside concordctl")
        try:
            rec.validate()
        except ConcordError as exc:
            raise ZooError(f"{self.path}: {exc}") from None
        return rec

    def _check_declared_params(self, g, architecture: Any, where: str) -> None:
        """The datasets in ``params/`` against what the architecture record allows (names, shapes;
        the record's own size is bounded), from their declared shapes alone, so a small file that
        declares a huge dataset is refused before anything is allocated."""
        from concordctl.teammates.policies import expected_arrays

        try:
            expected = expected_arrays(architecture, f"policy {g.attrs['id']}")
        except ConcordError as exc:
            raise ZooError(f"{self.path}: {exc}") from None
        declared = {k: tuple(d.shape) for k, d in g["params"].items()}
        for name in sorted(set(declared) | set(expected)):
            if name not in declared:
                raise ZooError(f"{where}: array {name!r} is missing")
            if name not in expected:
                raise ZooError(f"{where}: unexpected array {name!r} for a {architecture['class']!r} policy")
            if declared[name] != expected[name][0]:
                raise ZooError(f"{where}: array {name!r} declares shape {declared[name]}, expected "
                               f"{expected[name][0]}")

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
            ts = TrajectorySet(entry_id, arrays, _json_object(g, "provenance", where))
            stored = str(g.attrs["sha256"])
        except (KeyError, ValueError, TypeError, OSError, RecursionError, UnicodeDecodeError) as exc:
            raise ZooError(f"{where}: damaged entry ({exc.__class__.__name__}: {exc})") from None
        if _digest(ts.records(), ts.arrays) != stored:
            raise ZooError(f"{where}: checksum mismatch; the entry is corrupt or was modified outside concordctl")
        return ts


def lock_path(path: Path) -> Path:
    """The lock file of a zoo: ``<zoo>.lock`` beside it."""
    return path.with_name(path.name + ".lock")


def lock_zoo(path: str | Path):
    """Take the zoo's writer lock (refused at once while another live process holds it); a lock
    left by a killed writer is taken over and that writer's temporary copy removed."""
    from concordctl.locks import acquire

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ZooError(f"{path}: cannot create its folder ({_reason(exc)})") from None
    try:
        lock = acquire(lock_path(path), path, "this zoo")
    except ConcordError as exc:
        raise ZooError(str(exc)) from None
    if lock.stale_pid is not None:
        try:
            path.with_name(f".{path.name}.tmp-{lock.stale_pid}").unlink(missing_ok=True)
        except OSError:
            pass
    return lock


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or exc.__class__.__name__


def _short(exc: BaseException) -> str:
    """An HDF5 write error in one line: its ``error message = '...'`` part where it has one."""
    m = re.search(r"error message = '([^']*)'", str(exc))
    return m.group(1) if m else " ".join(_reason(exc).split())[:200]


class ZooWriter:
    """Changes to a zoo, applied all at once: ``with ZooWriter(path) as w: w.put(record)``.

    The writer works on a temporary copy next to the file and renames it over the file only when
    the ``with`` block ends without an error; a crash or an interruption leaves the old file as it
    was.  A lock file (``<zoo>.lock``) makes a second writer fail at once instead of interleaving.
    """

    def __init__(self, path: str | Path, held: Any = None):
        """``held``: the zoo's lock, already taken by the caller (see :func:`lock_zoo`), for a
        command that holds it from its start; the writer then neither takes nor releases it."""
        self.path = Path(path)
        self.lock = lock_path(self.path)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self._f = None
        self._held = held
        self._own_lock = None

    def __enter__(self) -> "ZooWriter":
        if self._held is None or not self._held.held:
            self._own_lock = lock_zoo(self.path)
        try:
            h5py = _h5py()
            self._f = h5py.File(self.tmp, "w")
            self._f.attrs["format"] = FORMAT
            self._f.attrs["schema_version"] = SCHEMA_VERSION
            if self.path.exists() or self.path.is_symlink():
                with Zoo(self.path) as old:  # refuses a file it cannot read; copying repacks the file
                    for name in old._f:
                        old._f.copy(old._f[name], self._f, name=name)
        except (OSError, RuntimeError) as exc:  # h5py reports a failed write (a full disk) as either
            self._cleanup()
            raise ZooError(f"{self.path}: cannot write the zoo ({_short(exc)}); it is unchanged") from None
        except BaseException:
            self._cleanup()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._commit()
            elif issubclass(exc_type, OSError):  # a write in the block failed (a full disk, a size limit)
                raise exc
        except (OSError, RuntimeError) as err:  # h5py reports a full disk as OSError or RuntimeError
            raise ZooError(f"{self.path}: cannot write the zoo ({_short(err)}); it is unchanged") from None
        finally:
            self._cleanup()

    def _commit(self) -> None:
        self._f.flush()
        self._f.close()
        self._f = None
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

    def _cleanup(self) -> None:
        """Close and remove the temporary copy and release the lock, whatever fails on the way."""
        if self._f is not None:
            try:
                self._f.close()
            except Exception:  # a copy that could not be flushed is deleted anyway
                pass
            self._f = None
        try:
            self.tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if self._own_lock is not None:
            self._own_lock.release()
            self._own_lock = None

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
