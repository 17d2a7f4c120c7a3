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


# ----------------------------------------------------------------------------------------------
# reading: every text file the toolkit reads goes through read_text (UTF-8, one ConcordError that
# names the file, and for a bad byte its offset); every YAML file through read_yaml
# ----------------------------------------------------------------------------------------------

MAX_SPEC_BYTES = 1 << 20  # stream specs and layout files: refused beyond 1 MiB, before parsing
MAX_YAML_NODES = 20_000  # values a YAML document may expand to, aliases included (a spec has a few hundred)


def _error(message: str):
    from concordctl.errors import ConcordError

    return ConcordError(message)


def read_bytes(path: Path | str, what: str = "file", max_bytes: int | None = None) -> bytes:
    """The bytes of ``path``; one ConcordError naming the file (and ``what`` it should be) when it is
    missing, a folder, unreadable or larger than ``max_bytes``."""
    p = Path(path)
    try:
        if p.is_dir():
            raise _error(f"{p}: is a folder, not a {what}")
        if max_bytes is not None:
            size = p.stat().st_size
            if size > max_bytes:
                raise _error(f"{p}: {size:,} bytes, too large for a {what} (at most {max_bytes:,} bytes)")
        with open(p, "rb") as fh:
            data = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise _error(f"{p}: {what} not found") from None
    except OSError as exc:
        raise _error(f"{p}: cannot read the {what} ({exc.strerror or exc})") from None
    if max_bytes is not None and len(data) > max_bytes:  # it grew, or is not a regular file
        raise _error(f"{p}: too large for a {what} (at most {max_bytes:,} bytes)")
    return data


def decode_utf8(data: bytes, source: str, what: str = "file") -> str:
    """``data`` decoded as UTF-8 (a leading byte-order mark dropped); ConcordError naming ``source``
    and the byte offset of the first byte that is not UTF-8."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = data[exc.start:exc.start + 1]
        line = data.count(b"\n", 0, exc.start) + 1
        raise _error(f"{source}: not UTF-8 text (the {what} has byte 0x{bad.hex()} at offset {exc.start}, "
                     f"line {line}); save it as UTF-8") from None
    return text[1:] if text.startswith("\ufeff") else text


def read_text(path: Path | str, what: str = "file", max_bytes: int | None = None) -> str:
    """A UTF-8 text file's content, with :func:`read_bytes`'s and :func:`decode_utf8`'s errors."""
    return decode_utf8(read_bytes(path, what, max_bytes), str(path), what)


def read_json(path: Path | str, what: str = "JSON file") -> Any:
    """A JSON file's content; one ConcordError naming the file (and the line) when it cannot be read,
    is not UTF-8 or is not valid JSON."""
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _error(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise _error(f"{path}: not valid JSON (nested too deeply)") from None


def _yaml_loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """A safe loader (no arbitrary objects) that refuses duplicate keys (plain PyYAML keeps the last
        one silently), recursive aliases, and aliases that expand beyond ``MAX_YAML_NODES`` values (an
        alias bomb): counted while composing, before anything is built."""

        def __init__(self, stream):
            super().__init__(stream)
            self._sizes: dict[int, int] = {}

        def compose_node(self, parent, index):
            event = self.peek_event()
            node = super().compose_node(parent, index)
            if isinstance(event, yaml.AliasEvent):
                if id(node) not in self._sizes:  # an alias of a value still being read
                    raise YamlTooLarge("a recursive alias (a value that contains itself)", event.start_mark)
                return node
            if isinstance(node, yaml.ScalarNode):
                size = 1
            else:
                children = node.value if isinstance(node, yaml.SequenceNode) else [x for kv in node.value for x in kv]
                size = 1
                for child in children:
                    size += self._sizes[id(child)]
            self._sizes[id(node)] = size
            if size > MAX_YAML_NODES:
                raise YamlTooLarge(f"its aliases expand to more than {MAX_YAML_NODES:,} values (an alias bomb?)",
                                   event.start_mark)
            return node

    def mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            try:
                dup = key in seen
                seen.add(key)
            except TypeError:
                dup = False
            if dup:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping", node.start_mark, f"found duplicate key {key!r}", key_node.start_mark)
        return loader.construct_mapping(node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return Loader


class YamlTooLarge(Exception):
    def __init__(self, problem: str, mark):
        super().__init__(problem)
        self.problem, self.problem_mark, self.context = problem, mark, None


def parse_yaml(text: str, source: str, what: str = "YAML file") -> Any:
    """``text`` parsed with the toolkit's one YAML loader; one ConcordError naming ``source``, the line
    and the column otherwise."""
    import yaml

    try:
        return yaml.load(text, Loader=_yaml_loader())
    except (yaml.YAMLError, YamlTooLarge) as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        context = getattr(exc, "context", None)
        line = ""
        if mark is not None:
            lines = text.splitlines()
            if 0 <= mark.line < len(lines):
                shown = lines[mark.line].strip()
                line = f": {(shown[:80] + '...') if len(shown) > 80 else shown!r}"
        kind = "refused" if isinstance(exc, YamlTooLarge) else "malformed YAML"
        raise _error(f"{source}: {kind}{where}{line}: {problem}" + (f" ({context})" if context else "")) from None
    except RecursionError:
        raise _error(f"{source}: refused: the {what} is nested too deeply") from None


def read_yaml(path: Path | str, what: str = "YAML file", max_bytes: int = MAX_SPEC_BYTES) -> Any:
    """A YAML file read with :func:`read_text` (at most ``max_bytes``) and :func:`parse_yaml`."""
    return parse_yaml(read_text(path, what, max_bytes), str(path), what)
