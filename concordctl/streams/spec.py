"""Stream specs: the YAML files that say which teammates a continual learner meets, in what order.

A stream spec names the environment (family, layout, horizon), the zoo file, the ordered tasks
(each one or more zoo teammates played together; zoo ids or selectors over the zoo), the env steps
per task, the evaluation settings and optional learner overrides.  The schema is in
``docs/streams.md``.

:func:`load_stream` parses and checks a spec; with ``resolve=True`` (the default) it also opens the
zoo, expands selectors into concrete ids in zoo order and checks every id (present, a policy, of
the stream's layout).  Every problem is one :class:`StreamError` whose message names the file and
the field as a dotted path (``teammates[3].select.kind``) and, where there is a choice, the
allowed values.  Nothing here imports torch.
"""

from __future__ import annotations

import difflib
import fnmatch
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import concordctl
from concordctl.errors import ConcordError
from concordctl.zoo import families
from concordctl.zoo.families import EnvFamily, EnvFieldError, UnknownFamily, get_family

# the env families' names; what each one allows (layouts or maps, default horizon, teammates per
# task) is its entry in concordctl.zoo.families
FAMILIES = tuple(families.FAMILIES)
SPEC_SUFFIXES = (".yaml", ".yml")
BUILTIN_DIR = Path(concordctl.__file__).resolve().parents[1] / "stream_specs"
LOCAL_DIR = Path("stream_specs")  # relative to the current working directory

_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_ID = re.compile(r"^[A-Za-z0-9_.+-]+(/[A-Za-z0-9_.+-]+)*$")  # as concordctl.teammates.store.check_id
_TOP_KEYS = ("name", "description", "env", "zoo", "teammates", "steps_per_teammate", "eval", "learner", "zoo_budget")
ZOO_BUDGETS = ("quick", "default", "paper")  # `zoo build --budget` names a spec's zoo_budget may take
_ENV_KEYS = ("family", "layout", "horizon", "layout_file")
_EVAL_KEYS = ("test_episodes", "recognition_episodes", "recognition_draws", "epsilon", "extra")
#: ``eval.extra: human``: the layout's held-out human proxy, as ``zoo build --bc-human`` names it;
#: on the layouts of its family's ``human_layouts`` (the 2019 human data) the default
HUMAN_EXTRA = "human"
_TASK_KEYS = ("id", "ids", "label", "select")
_SELECT_KEYS = ("kind", "checkpoint", "match", "count")


class StreamError(ConcordError):
    """A stream spec that cannot be used; the message names the file and the field."""


# ----------------------------------------------------------------------------------------------
# the parsed spec
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EnvSpec:
    family: str  # a name in concordctl.zoo.families.FAMILIES ("overcooked", "combat")
    layout: str  # canonical Overcooked layout name (a layout file's: its name), or the combat map name
    horizon: int
    layout_file: str | None = None  # the layout file the layout was read from (None: a built-in layout)


@dataclass(frozen=True)
class EvalSpec:
    test_episodes: int = 32
    recognition_episodes: int = 2
    epsilon: float = 0.0  # share of uniformly random actions mixed into the evaluated policy
    # teammates outside the stream that `eval matrix` adds as rows: zoo ids, or "human" (the layout's
    # h-proxy); None: not given, which on the human-data layouts means [human] if the zoo holds it
    extra: tuple[str, ...] | None = None
    # independent recognitions of each teammate a checkpoint makes, each of recognition_episodes episodes,
    # the test episodes shared out among them; None: one before every test episode (a divisor of test_episodes)
    recognition_draws: int | None = None


@dataclass(frozen=True)
class TaskSpec:
    """One task of the stream: the zoo ids played together as the teammates (Overcooked: exactly 1)."""

    label: str
    ids: tuple[str, ...]


@dataclass(frozen=True)
class Selector:
    """An unexpanded ``select:`` entry (only in specs loaded with ``resolve=False``).

    ``kind`` and ``checkpoint`` are tuples of allowed values (``None``: any); ``match`` is a glob on
    the id (``fnmatch``, case-sensitive); ``count`` is how many to take (``None``: all that match).
    """

    kind: tuple[str, ...] | None = None
    checkpoint: tuple[str, ...] | None = None
    match: str | None = None
    count: int | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.kind is not None:
            out["kind"] = list(self.kind)
        if self.checkpoint is not None:
            out["checkpoint"] = list(self.checkpoint)
        if self.match is not None:
            out["match"] = self.match
        if self.count is not None:
            out["count"] = self.count
        return out

    def describe(self) -> str:
        parts = [f"{k}={','.join(v) if isinstance(v, list) else v}" for k, v in self.to_dict().items()]
        return "select " + (" ".join(parts) or "(every policy)")


@dataclass(frozen=True)
class StreamSpec:
    name: str
    path: Path | None  # the file it was read from (None: built from a dict)
    env: EnvSpec
    zoo: Path  # as written (relative paths are relative to the working directory)
    tasks: tuple[TaskSpec | Selector, ...]  # all TaskSpec once resolved
    steps_per_teammate: int
    eval: EvalSpec = field(default_factory=EvalSpec)
    learner: dict[str, Any] = field(default_factory=dict, hash=False)
    description: str = ""
    # the `zoo build --budget` the stream's teammates are meant to come from ("": not said); used
    # for the build hint and train's warning, not recorded in a run's config
    zoo_budget: str = ""

    @property
    def resolved(self) -> bool:
        """True when every task is a concrete TaskSpec (no selector left to expand)."""
        return all(isinstance(t, TaskSpec) for t in self.tasks)

    @property
    def labels(self) -> list[str]:
        return [t.label for t in self.tasks if isinstance(t, TaskSpec)]

    @property
    def teammate_ids(self) -> list[str]:
        """Every zoo id of the stream, in task order."""
        return [i for t in self.tasks if isinstance(t, TaskSpec) for i in t.ids]

    @property
    def total_steps(self) -> int | None:
        return self.steps_per_teammate * len(self.tasks) if self.resolved else None


# ----------------------------------------------------------------------------------------------
# finding spec files
# ----------------------------------------------------------------------------------------------

def _spec_files(directory: Path) -> dict[str, Path]:
    if not directory.is_dir():
        return {}
    out: dict[str, Path] = {}
    for suffix in reversed(SPEC_SUFFIXES):  # .yaml wins over .yml
        for f in sorted(directory.glob(f"*{suffix}")):
            if f.is_file():
                out[f.stem] = f
    return out


def list_streams() -> list[str]:
    """Names of the specs that :func:`find_stream` finds by name (``./stream_specs/`` and the
    repository's ``stream_specs/``), sorted."""
    return sorted(set(_spec_files(LOCAL_DIR)) | set(_spec_files(BUILTIN_DIR)))


def find_stream(name_or_path: str | Path) -> Path:
    """The spec file for a path (``.yaml``/``.yml``) or a built-in name (``coord_ring`` ->
    ``stream_specs/coord_ring.yaml``, looked up in ``./stream_specs/`` first, then in the
    repository's ``stream_specs/``)."""
    text = str(name_or_path)
    looks_like_path = (isinstance(name_or_path, Path) or Path(text).suffix in SPEC_SUFFIXES
                       or "/" in text or "\\" in text)
    if looks_like_path:
        p = Path(name_or_path)
        if p.is_file():
            return p
        if p.is_dir():
            raise StreamError(f"{p}: is a directory, not a stream spec file")
        builtin = _spec_files(LOCAL_DIR).get(p.stem) or _spec_files(BUILTIN_DIR).get(p.stem)
        if builtin is not None:  # specs/coord_ring.yaml: the built-in of that name is in stream_specs/
            raise StreamError(f"{p}: stream spec file not found; did you mean {_shown(builtin)} "
                              f"(or the built-in name {p.stem!r})?")
        raise StreamError(f"{p}: stream spec file not found" + _known_hint())
    if not text:
        raise StreamError("empty stream name" + _known_hint())
    for directory in (LOCAL_DIR, BUILTIN_DIR):
        for suffix in SPEC_SUFFIXES:
            p = directory / f"{text}{suffix}"
            if p.is_file():
                return p
    names = list_streams()
    close = difflib.get_close_matches(text, names, n=1)
    raise StreamError(f"unknown stream {text!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                      + _known_hint() + "; or give a path to a .yaml file")


def _shown(path: Path) -> str:
    """A spec path as the user would type it: relative to the working directory where it can be."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _known_hint() -> str:
    names = list_streams()
    return f"; built-in streams: {', '.join(names)}" if names else "; no built-in streams found"


# ----------------------------------------------------------------------------------------------
# parsing
# ----------------------------------------------------------------------------------------------

class _Ctx:
    """Where errors point: the source (a file name) and a dotted field path."""

    def __init__(self, source: str):
        self.source = source

    def error(self, where: str, msg: str) -> StreamError:
        return StreamError(f"{self.source}: field '{where}': {msg}" if where else f"{self.source}: {msg}")


def _type_name(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a mapping"}.get(type(v), type(v).__name__)


def _mapping(ctx: _Ctx, v: Any, where: str, keys: tuple[str, ...], what: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ctx.error(where, f"expected {what}, got {_type_name(v)} ({v!r})")
    for k in v:
        if not isinstance(k, str):
            raise ctx.error(where, f"keys must be strings, got {k!r}; allowed keys: {', '.join(keys)}")
        if k not in keys:
            close = difflib.get_close_matches(k, keys, n=1)
            sub = f"{where}.{k}" if where else k
            raise ctx.error(sub, f"unknown key {k!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                            + f"; allowed keys{' of ' + where if where else ''}: {', '.join(keys)}")
    return v


def _positive_int(ctx: _Ctx, v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ctx.error(where, f"expected a positive integer, got {_type_name(v)} ({v!r})")
    if v <= 0:
        raise ctx.error(where, f"must be a positive integer, got {v}")
    return v


def parse_budget(v: Any, where: str = "steps_per_teammate", source: str = "stream spec") -> int:
    """Env steps from an integer, a whole float (``5.0e6``) or a string such as ``"5M"``,
    ``"200k"``, ``"1.5M"``, ``"200_000"``, parsed as an integer by
    :func:`concordctl.learners.budget.parse_steps` (at most 10^9)."""
    from concordctl.learners.budget import parse_steps

    ctx = _Ctx(source)
    hint = "expected a positive number of env steps: an integer (200000) or a string like \"200k\", \"5M\""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise ctx.error(where, f"{hint}, got {_type_name(v)} ({v!r})")
    try:
        return parse_steps(v)
    except ValueError as exc:
        raise ctx.error(where, str(exc)) from None


def _env(ctx: _Ctx, raw: Any) -> EnvSpec:
    if raw is None:
        raise ctx.error("env", "missing; e.g. env: {family: overcooked, layout: coordination_ring, horizon: 400}")
    env = _mapping(ctx, raw, "env", _ENV_KEYS, "a mapping with family, layout and horizon")
    name = env.get("family", families.DEFAULT_FAMILY)
    try:
        fam = get_family(name)
    except UnknownFamily as exc:
        raise ctx.error("env.family", str(exc)) from None
    if "layout" not in env or env["layout"] is None:
        raise ctx.error("env.layout", "missing; " + fam.layout_missing())
    layout = env["layout"]
    if not isinstance(layout, str) or not layout:
        raise ctx.error("env.layout", f"expected a layout name, got {_type_name(layout)} ({layout!r})")
    layout_file = env.get("layout_file")
    if layout_file is not None and not fam.layout_files:
        with_files = " and ".join(f.title for f in families.FAMILIES.values() if f.layout_files)
        raise ctx.error("env.layout_file", f"only {with_files} layouts come from files")
    try:
        layout, layout_file = fam.check_layout(layout, layout_file)
    except EnvFieldError as exc:
        raise ctx.error(exc.field, exc.message) from None
    if "horizon" in env:
        horizon = _positive_int(ctx, env["horizon"], "env.horizon")
    elif fam.default_horizon is not None:
        horizon = fam.default_horizon
    else:
        raise ctx.error("env.horizon", f"missing; the {fam.name} family has no default episode limit "
                        f"(give a positive integer, e.g. {fam.horizon_example})")
    return EnvSpec(family=fam.name, layout=layout, horizon=horizon, layout_file=layout_file)


def _zoo_id(ctx: _Ctx, v: Any, where: str) -> str:
    if not isinstance(v, str):
        raise ctx.error(where, f"expected a zoo id such as coordination_ring/mep-0/final, got {_type_name(v)} ({v!r})")
    if not _ID.fullmatch(v) or any(p in (".", "..") for p in v.split("/")):
        raise ctx.error(where, f"{v!r} is not a valid zoo id: use path segments of letters, digits and _ . + - "
                        "separated by '/', e.g. coordination_ring/mep-0/final")
    return v


def _label(ctx: _Ctx, v: Any, where: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ctx.error(where, f"expected a non-empty string, got {_type_name(v)} ({v!r})")
    if any(ord(c) < 32 for c in v):
        raise ctx.error(where, f"{v!r}: a label cannot hold control characters (newlines, tabs)")
    return v.strip()


def _str_choices(ctx: _Ctx, v: Any, where: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    values = v if isinstance(v, list) else [v]
    if not values:
        raise ctx.error(where, f"an empty list matches nothing; allowed: {', '.join(allowed)}")
    for i, x in enumerate(values):
        w = f"{where}[{i}]" if isinstance(v, list) else where
        if not isinstance(x, str) or x not in allowed:
            raise ctx.error(w, f"{x!r} is not one of {', '.join(allowed)}")
    return tuple(dict.fromkeys(values))


def _selector(ctx: _Ctx, raw: Any, where: str) -> Selector:
    from concordctl.teammates.store import CHECKPOINTS, KINDS

    sel = _mapping(ctx, raw, where, _SELECT_KEYS, "a mapping with kind, checkpoint, match and/or count")
    kind = _str_choices(ctx, sel["kind"], f"{where}.kind", KINDS) if sel.get("kind") is not None else None
    checkpoint = (_str_choices(ctx, sel["checkpoint"], f"{where}.checkpoint", CHECKPOINTS)
                  if sel.get("checkpoint") is not None else None)
    match = sel.get("match")
    if match is not None and (not isinstance(match, str) or not match):
        raise ctx.error(f"{where}.match", f"expected a glob on the id such as 'coordination_ring/mep-*/final', "
                        f"got {_type_name(match)} ({match!r})")
    count = _positive_int(ctx, sel["count"], f"{where}.count") if sel.get("count") is not None else None
    return Selector(kind=kind, checkpoint=checkpoint, match=match, count=count)


def default_label(entry_id: str) -> str:
    """``layout/member/checkpoint`` and ``layout/member`` -> ``member``; any other id is its own label."""
    parts = entry_id.split("/")
    return parts[1] if len(parts) in (2, 3) else entry_id


def _task_size(ctx: _Ctx, fam: EnvFamily, env: EnvSpec, ids: tuple[str, ...], where: str) -> None:
    """Refuse a task of the wrong number of teammates for the family and layout."""
    wrong = fam.task_error(env.layout, ids)
    if wrong:
        raise ctx.error(where + wrong[0], wrong[1])


def _task(ctx: _Ctx, raw: Any, where: str, env: EnvSpec) -> TaskSpec | Selector:
    fam = get_family(env.family)
    if isinstance(raw, str):
        ids = (_zoo_id(ctx, raw, where),)
        _task_size(ctx, fam, env, ids, where)
        return TaskSpec(label="", ids=ids)
    if not isinstance(raw, dict):
        raise ctx.error(where, f"expected a zoo id or a mapping with id, ids or select, got {_type_name(raw)} ({raw!r})")
    entry = _mapping(ctx, raw, where, _TASK_KEYS, "a mapping")
    given = [k for k in ("id", "ids", "select") if k in entry]
    if len(given) != 1:
        raise ctx.error(where, ("give exactly one of id, ids, select" if given else "missing the teammate: give one "
                                "of id (a zoo id), ids (several played together) or select (a selector)")
                        + (f"; found {', '.join(given)}" if given else ""))
    if "select" in entry:
        if "label" in entry:
            raise ctx.error(f"{where}.label", "a selector expands to several tasks and takes no label "
                            "(list the ids one by one to label them)")
        return _selector(ctx, entry["select"], f"{where}.select")
    if "id" in entry:
        ids = (_zoo_id(ctx, entry["id"], f"{where}.id"),)
    else:
        raw_ids = entry["ids"]
        if not isinstance(raw_ids, list) or not raw_ids:
            got = "an empty list" if raw_ids == [] else f"{_type_name(raw_ids)} ({raw_ids!r})"
            raise ctx.error(f"{where}.ids", f"expected a non-empty list of zoo ids, got {got}")
        ids = tuple(_zoo_id(ctx, x, f"{where}.ids[{i}]") for i, x in enumerate(raw_ids))
        for i, x in enumerate(ids):
            if x in ids[:i] and not fam.combinations:  # a combination may hold one policy twice (P&P)
                raise ctx.error(f"{where}.ids[{i}]", f"duplicate teammate {x!r} in one task")
    _task_size(ctx, fam, env, ids, where)
    label = _label(ctx, entry["label"], f"{where}.label") if entry.get("label") is not None else ""
    return TaskSpec(label=label, ids=ids)


def _learner(ctx: _Ctx, raw: Any) -> dict[str, Any]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ctx.error("learner", f"expected a mapping of hyper-parameter overrides (e.g. beta_reg: 2.0), "
                        f"got {_type_name(raw)} ({raw!r})")

    def plain(v: Any, where: str) -> Any:
        if v is None or isinstance(v, (bool, int, str)):
            return v
        if isinstance(v, float):
            if not math.isfinite(v):
                raise ctx.error(where, f"{v!r} is not a finite number")
            return v
        if isinstance(v, list):
            return [plain(x, f"{where}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, dict):
            out = {}
            for k, x in v.items():
                if not isinstance(k, str):
                    raise ctx.error(where, f"keys must be strings, got {k!r}")
                out[k] = plain(x, f"{where}.{k}")
            return out
        raise ctx.error(where, f"expected a number, string, boolean or list, got {_type_name(v)} ({v!r})")

    return plain(raw, "learner")


MAX_TEXT = 10_000  # characters in any text field of a spec (a description, a label, a path)


def _bound_text(ctx: _Ctx, v: Any, where: str) -> None:
    """Refuse a text field longer than MAX_TEXT characters (it would be copied into every config.json)."""
    if isinstance(v, str) and len(v) > MAX_TEXT:
        raise ctx.error(where, f"a text of {len(v):,} characters; at most {MAX_TEXT:,} are allowed")
    if isinstance(v, dict):
        for k, x in v.items():
            _bound_text(ctx, k, where)
            _bound_text(ctx, x, f"{where}.{k}" if where else str(k))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            _bound_text(ctx, x, f"{where}[{i}]")


def _finish_labels(ctx: _Ctx, tasks: list[TaskSpec | Selector], wheres: list[str],
                   fam: EnvFamily) -> tuple[TaskSpec | Selector, ...]:
    """Fill default labels (short ones, the full id where short ones would collide) and check that
    the labels and the ids are unique across the stream (a family of ``combinations``, combat: the
    tuples of ids, since one policy may play in several combinations, P&P and P&E)."""
    concrete = [(t, w) for t, w in zip(tasks, wheres) if isinstance(t, TaskSpec)]
    seen_ids: dict[str, str] = {}
    for t, w in concrete:
        for x in (["+".join(t.ids)] if fam.combinations else t.ids):
            if x in seen_ids:
                what = "combination of teammates" if fam.combinations else "teammate"
                raise ctx.error(w, f"duplicate {what} {x!r}: already {seen_ids[x]} (each appears once "
                                "in a stream; a selector's `match` can leave one out)")
            seen_ids[x] = f"in {w}"
    short = {id(t): "+".join(default_label(x) for x in t.ids) for t, _ in concrete if not t.label}
    explicit = {t.label for t, _ in concrete if t.label}
    counts: dict[str, int] = {}
    for v in short.values():
        counts[v] = counts.get(v, 0) + 1
    out: list[TaskSpec | Selector] = []
    labels: dict[str, str] = {}
    for t, w in zip(tasks, wheres):
        if isinstance(t, TaskSpec):
            label = t.label
            if not label:
                label = short[id(t)]
                if counts[label] > 1 or label in explicit:
                    label = "+".join(t.ids)
            if label in labels:
                raise ctx.error(f"{w}.label" if t.label else w, f"duplicate label {label!r}: already the label "
                                f"of {labels[label]}; give each task its own label")
            labels[label] = w
            t = TaskSpec(label=label, ids=t.ids)
        out.append(t)
    return tuple(out)


def _parse(data: Any, source: str, path: Path | None, default_name: str | None,
           tasks_field: str = "teammates") -> StreamSpec:
    ctx = _Ctx(source)
    if data is None:
        raise ctx.error("", "the spec is empty; see docs/streams.md for the schema")
    _bound_text(ctx, data, "")
    keys = _TOP_KEYS if tasks_field == "teammates" else tuple(tasks_field if k == "teammates" else k for k in _TOP_KEYS)
    top = _mapping(ctx, data, "", keys, "a mapping with the stream's fields (see docs/streams.md)")
    name = top.get("name", default_name)
    if name is None:
        raise ctx.error("name", "missing")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ctx.error("name", f"{name!r}: use letters, digits and _ . - only")
    description = top.get("description")
    description = "" if description is None else description
    if not isinstance(description, str):
        raise ctx.error("description", f"expected a string, got {_type_name(description)}")
    env = _env(ctx, top.get("env"))
    zoo_raw = top.get("zoo")
    if zoo_raw is None:
        zoo = Path("zoo") / f"{env.layout}.h5"
    elif isinstance(zoo_raw, str) and zoo_raw.strip():
        zoo = Path(zoo_raw)
    else:
        raise ctx.error("zoo", f"expected the path of a zoo file, got {_type_name(zoo_raw)} ({zoo_raw!r})")
    zoo_budget = top.get("zoo_budget")
    if zoo_budget is None:
        zoo_budget = ""
    elif zoo_budget not in ZOO_BUDGETS:
        raise ctx.error("zoo_budget", f"{zoo_budget!r} is not a zoo build budget; allowed: {', '.join(ZOO_BUDGETS)}")
    if "steps_per_teammate" not in top:
        raise ctx.error("steps_per_teammate", "missing; give the env steps per task, e.g. 200000 or \"5M\"")
    steps = parse_budget(top["steps_per_teammate"], "steps_per_teammate", source)
    ev_raw = top.get("eval")
    ev = _mapping(ctx, {} if ev_raw is None else ev_raw, "eval", _EVAL_KEYS,
                  "a mapping with test_episodes, recognition_episodes, recognition_draws, epsilon and extra")
    ev_args: dict[str, Any] = {k: _positive_int(ctx, ev[k], f"eval.{k}") for k in _EVAL_KEYS[:3] if k in ev}
    if "recognition_draws" in ev_args:
        E, D = ev_args.get("test_episodes", EvalSpec.test_episodes), ev_args["recognition_draws"]
        if E % D:
            raise ctx.error("eval.recognition_draws", f"must divide eval.test_episodes ({E}), got {D}; allowed: "
                            + ", ".join(str(d) for d in range(1, E + 1) if E % d == 0))
    if "epsilon" in ev:
        e = ev["epsilon"]
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not 0 <= e <= 1:
            raise ctx.error("eval.epsilon", f"expected a number from 0 to 1, got {_type_name(e)} ({e!r})")
        ev_args["epsilon"] = float(e)
    if "extra" in ev:
        ev_args["extra"] = _eval_extra(ctx, ev["extra"], env)
    ev_spec = EvalSpec(**ev_args)
    learner = _learner(ctx, top.get("learner"))
    raw_tasks = top.get(tasks_field)
    if raw_tasks is None:
        raise ctx.error(tasks_field, "missing; list the stream's teammates (zoo ids or selectors)")
    if not isinstance(raw_tasks, list):
        raise ctx.error(tasks_field, f"expected a list of teammates, got {_type_name(raw_tasks)}")
    if not raw_tasks:
        raise ctx.error(tasks_field, "the stream has zero tasks; list at least one teammate")
    wheres = [f"{tasks_field}[{i}]" for i in range(len(raw_tasks))]
    tasks = [_task(ctx, t, w, env) for t, w in zip(raw_tasks, wheres)]
    return StreamSpec(name=name, path=path, env=env, zoo=zoo, tasks=_finish_labels(ctx, tasks, wheres, get_family(env.family)),
                      steps_per_teammate=steps, eval=ev_spec, learner=learner, description=description.strip(),
                      zoo_budget=zoo_budget)


def read_yaml(path: Path) -> Any:
    """A spec file parsed by the toolkit's one YAML loader (:func:`concordctl.fileio.read_yaml`: UTF-8,
    at most 1 MiB, no duplicate keys, no alias bombs); every problem a StreamError naming the file."""
    from concordctl.fileio import read_yaml as read

    try:
        return read(path, "stream spec")
    except StreamError:
        raise
    except ConcordError as exc:
        raise StreamError(str(exc)) from None


# ----------------------------------------------------------------------------------------------
# resolving against the zoo
# ----------------------------------------------------------------------------------------------

def _build_hint(spec: StreamSpec) -> str:
    """The exact command that builds the teammates the spec asks for, with its expected time
    ("build it with `...` (about 34 min on ...)"): its family's (:meth:`EnvFamily.build_hint`)."""
    return get_family(spec.env.family).build_hint(spec)


def resolve(spec: StreamSpec, zoo_override: Path | str | None = None) -> StreamSpec:
    """Open the zoo, expand selectors (zoo order: ``Zoo.ids()``) and check every teammate."""
    from concordctl.teammates.store import Zoo, ZooError

    source = str(spec.path) if spec.path is not None else f"stream {spec.name}"
    ctx = _Ctx(source)
    zoo_path = Path(zoo_override) if zoo_override is not None else spec.zoo
    zoo_field = "zoo"
    given = " (given in place of the spec's zoo)" if zoo_override is not None else ""
    if zoo_path.is_dir():
        raise ctx.error(zoo_field, f"{zoo_path}{given} is a folder, not a zoo file (an HDF5 file such as "
                        f"zoo/{spec.env.layout}.h5)")
    if not zoo_path.is_file():
        raise ctx.error(zoo_field, f"zoo file {zoo_path}{given} not found"
                        + (f" (relative to the working directory {Path.cwd()})" if not zoo_path.is_absolute() else "")
                        + f"; {_build_hint(spec)}, or point `zoo:` at an existing file")
    try:
        with Zoo(zoo_path) as z:
            ids = z.ids()
            traj = set(z.trajectory_ids())
            prov = {i: z.summary(i).get("provenance", {}) for i in ids}
    except ZooError as exc:
        raise ctx.error(zoo_field, f"{exc}{given}") from None
    layout = spec.env.layout
    fam = get_family(spec.env.family)

    def check(entry_id: str, where: str) -> None:
        if entry_id in traj and entry_id not in prov:
            raise ctx.error(where, f"{entry_id!r} is a trajectory set in {zoo_path}, not a policy; "
                            "a teammate must be a policy")
        if entry_id not in prov:
            close = difflib.get_close_matches(entry_id, ids, n=3)
            raise ctx.error(where, f"{entry_id!r} is not in the zoo {zoo_path}"
                            + (f"; did you mean {', '.join(close)}?" if close else "")
                            + f" (the zoo holds {len(ids)} policies; `concordctl zoo list --zoo {zoo_path}` lists them); "
                            + f"or {_build_hint(spec).replace('build it', 'build the teammates')}")
        lay = fam.zoo_layout(str(prov[entry_id].get("layout", "")))
        if lay != layout:
            raise ctx.error(where, f"{entry_id!r} in {zoo_path} is a policy of layout {lay or '(none)'!r}, "
                            f"but the stream plays {layout!r}")

    tasks: list[TaskSpec | Selector] = []
    wheres: list[str] = []
    for i, t in enumerate(spec.tasks):
        where = f"teammates[{i}]"
        if isinstance(t, TaskSpec):
            for k, x in enumerate(t.ids):
                check(x, where if len(t.ids) == 1 else f"{where}.ids[{k}]")
            tasks.append(t)
            wheres.append(where)
            continue
        matches = [x for x in ids
                   if fam.zoo_layout(str(prov[x].get("layout", ""))) == layout
                   and (t.kind is None or prov[x].get("kind") in t.kind)
                   and (t.checkpoint is None or prov[x].get("checkpoint") in t.checkpoint)
                   and (t.match is None or fnmatch.fnmatchcase(x, t.match))]
        if not matches:
            raise ctx.error(f"{where}.select", f"{t.describe()} matches no policy of layout {layout!r} in {zoo_path}"
                            f" (it holds {len(ids)} policies: `concordctl zoo list --zoo {zoo_path}`); loosen the "
                            f"selector, or {_build_hint(spec).replace('build it', 'build them')}")
        if t.count is not None and len(matches) < t.count:
            raise ctx.error(f"{where}.select.count", f"asks for {t.count} policies but only {len(matches)} of layout "
                            f"{layout!r} in {zoo_path} match {t.describe()}: {', '.join(matches)}")
        for x in matches[:t.count]:
            tasks.append(TaskSpec(label="", ids=(x,)))
            wheres.append(f"{where}.select")
    if not tasks:
        raise ctx.error("teammates", "the stream has zero tasks")
    # explicit labels survive; default ones are recomputed over the expanded list (a selector may
    # have added an id whose short label collides with one of them)
    relabelled = [TaskSpec(label=t.label if _was_explicit(t) else "", ids=t.ids) for t in tasks]
    return StreamSpec(name=spec.name, path=spec.path, env=spec.env, zoo=zoo_path,
                      tasks=_finish_labels(ctx, relabelled, wheres, fam), steps_per_teammate=spec.steps_per_teammate,
                      eval=spec.eval, learner=spec.learner, description=spec.description,
                      zoo_budget=spec.zoo_budget)


def _was_explicit(t: TaskSpec) -> bool:
    """Whether a task's label is its own (a label equal to one of the default forms counts as default)."""
    return t.label not in ("+".join(default_label(x) for x in t.ids), "+".join(t.ids))


# ----------------------------------------------------------------------------------------------
# the public entry points
# ----------------------------------------------------------------------------------------------

def load_stream(name_or_path: str | Path, *, resolve: bool = True, zoo_override: Path | str | None = None) -> StreamSpec:
    """Read, check and (with ``resolve=True``) resolve a stream spec given by path or built-in name."""
    path = find_stream(name_or_path)
    spec = _parse(read_yaml(path), str(path), path, path.stem)
    if zoo_override is not None and not resolve:
        spec = StreamSpec(name=spec.name, path=spec.path, env=spec.env, zoo=Path(zoo_override), tasks=spec.tasks,
                          steps_per_teammate=spec.steps_per_teammate, eval=spec.eval, learner=spec.learner,
                          description=spec.description, zoo_budget=spec.zoo_budget)
    return _resolve(spec, zoo_override) if resolve else spec


_resolve = resolve


def to_dict(spec: StreamSpec) -> dict[str, Any]:
    """The spec as plain JSON-able data (for a run's ``config.json``); :func:`from_dict` reverses it."""
    tasks: list[dict[str, Any]] = []
    for t in spec.tasks:
        if isinstance(t, TaskSpec):
            tasks.append({"label": t.label, "ids": list(t.ids)})
        else:
            tasks.append({"select": t.to_dict()})
    return {
        "name": spec.name,
        "path": str(spec.path) if spec.path is not None else None,
        "description": spec.description,
        "env": {"family": spec.env.family, "layout": spec.env.layout, "horizon": spec.env.horizon,
                # written only for a layout file, so the records of built-in layouts stay the same
                **({"layout_file": spec.env.layout_file} if spec.env.layout_file else {})},
        "zoo": str(spec.zoo),
        "tasks": tasks,
        "steps_per_teammate": spec.steps_per_teammate,
        "eval": {"test_episodes": spec.eval.test_episodes, "recognition_episodes": spec.eval.recognition_episodes,
                 # written only when set, so the records of runs from before the field stay the same
                 **({"recognition_draws": spec.eval.recognition_draws} if spec.eval.recognition_draws else {}),
                 **({"epsilon": spec.eval.epsilon} if spec.eval.epsilon else {}),
                 **({"extra": list(spec.eval.extra)} if spec.eval.extra is not None else {})},
        "learner": _copy(spec.learner),
        "resolved": spec.resolved,
    }


def _eval_extra(ctx, raw: Any, env: EnvSpec) -> tuple[str, ...]:
    """``eval.extra``: a list of zoo ids and/or ``human`` (also one such string alone); ``[]`` for none."""
    items = [raw] if isinstance(raw, str) else raw
    if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
        raise ctx.error("eval.extra", f"expected a list of zoo ids and/or {HUMAN_EXTRA!r}, got {_type_name(raw)} "
                        f"({raw!r})")
    out: list[str] = []
    for i, x in enumerate(items):
        where = f"eval.extra[{i}]" if not isinstance(raw, str) else "eval.extra"
        if x == HUMAN_EXTRA:
            if env.layout not in get_family(env.family).human_layouts:
                raise ctx.error(where, f"{HUMAN_EXTRA!r} needs a layout of the 2019 human data "
                                f"({', '.join(families.human_data_layouts())}); {env.layout!r} has none")
        elif not _ID.fullmatch(x):
            raise ctx.error(where, f"expected a zoo id (e.g. {env.layout}/sp-0/final) or {HUMAN_EXTRA!r}, got {x!r}")
        if x not in out:
            out.append(x)
    return tuple(out)


def extra_teammates(spec: StreamSpec) -> tuple[list[str], bool]:
    """The zoo ids ``eval matrix`` adds as rows by the spec's ``eval.extra`` (``human`` becomes
    ``<layout>/h-proxy/final``), and whether they are required: True when the spec names them
    (a missing one is an error), False for the default ``[human]`` of the human-data layouts
    (left out where the zoo does not hold it)."""
    given = spec.eval.extra
    if given is None:
        if spec.env.layout not in get_family(spec.env.family).human_layouts:
            return [], False
        given, required = (HUMAN_EXTRA,), False
    else:
        required = True
    return [f"{spec.env.layout}/h-proxy/final" if x == HUMAN_EXTRA else x for x in given], required


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def from_dict(data: dict[str, Any], source: str = "stream config") -> StreamSpec:
    """A spec from :func:`to_dict`'s output, checked as a spec file is (the zoo is not opened)."""
    ctx = _Ctx(source)
    allowed = ("name", "path", "description", "env", "zoo", "tasks", "steps_per_teammate", "eval", "learner",
               "resolved")
    d = _mapping(ctx, data, "", allowed, "a mapping written by concordctl.streams.to_dict")
    raw = {k: v for k, v in d.items() if k not in ("path", "resolved")}
    path = d.get("path")
    if path is not None and not isinstance(path, str):
        raise ctx.error("path", f"expected a string or null, got {_type_name(path)}")
    return _parse(raw, source, Path(path) if path is not None else None, None, tasks_field="tasks")
