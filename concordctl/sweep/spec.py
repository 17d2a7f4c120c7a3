"""Sweep files: a grid of streams x learners x seeds, checked field by field and expanded to runs.

```yaml
name: paper_overcooked                 # the sweep's name (default: the file's stem)
streams: [coord_ring, many_orders]     # built-in stream names or spec paths
learners:                              # an algorithm name, or a mapping with settings of its own
  - concord
  - {algo: ewc, set: {ewc_lambda: 100}}
  - {algo: concord, label: concord-b1, set: {beta_reg: 1.0}}
seeds: [0, 1, 2, 3, 4]                 # a list of integers, or a count (5 -> 0..4)
steps_per_teammate: 1M                 # optional: every stream's budget
results: results                       # optional: the folder of the run folders
report: {out: results/paper-report, reference: concord}   # optional
```

A run is ``(stream, label, seed)``; its folder is ``<results>/<stream>__<label>__s<seed>`` as
``concordctl train`` names it, so a sweep picks up runs trained by hand and the other way round.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from concordctl.errors import ConcordError

_TOP_KEYS = ("name", "description", "streams", "learners", "seeds", "steps_per_teammate", "results", "report")
_LEARNER_KEYS = ("algo", "label", "set")
_REPORT_KEYS = ("out", "reference")
_LABEL_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-")


class SweepError(ConcordError):
    """A sweep file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class LearnerEntry:
    algo: str
    label: str
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass
class Job:
    """One run of the grid: where it lives and the configuration it records."""

    name: str            # <stream>__<label>__s<seed>
    stream: str
    algo: str
    label: str
    seed: int
    run_dir: Path
    config: dict         # what config.json holds (runs.run.run_config)
    zoo: Path            # the zoo file the run's teammates come from
    teammates: int
    steps_per_teammate: int


@dataclass
class SweepSpec:
    name: str
    source: str
    streams: list[str]
    learners: list[LearnerEntry]
    seeds: list[int]
    steps_per_teammate: Optional[int] = None
    results: Path = Path("results")
    report_out: Optional[Path] = None
    reference: str = "concord"
    description: str = ""

    @property
    def report_dir(self) -> Path:
        return self.report_out if self.report_out is not None else self.results / f"{self.name}-report"


def _err(source: str, where: str, msg: str) -> SweepError:
    return SweepError(f"{source}: field '{where}': {msg}" if where else f"{source}: {msg}")


def _type(v: Any) -> str:
    from concordctl.streams.spec import _type_name

    return _type_name(v)


def _check_keys(source: str, raw: Any, where: str, keys: tuple[str, ...], what: str) -> dict:
    if not isinstance(raw, dict):
        raise _err(source, where, f"expected {what}, got {_type(raw)} ({raw!r})")
    for k in raw:
        if k not in keys:
            close = difflib.get_close_matches(str(k), keys, n=1)
            sub = f"{where}.{k}" if where else str(k)
            raise _err(source, sub, f"unknown key {k!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                       + f"; allowed keys: {', '.join(keys)}")
    return raw


def _str_list(source: str, raw: Any, where: str) -> list[str]:
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise _err(source, where, f"expected a non-empty list of names, got {_type(raw)} ({raw!r})")
    for k, v in enumerate(raw):
        if not isinstance(v, str) or not v:
            raise _err(source, f"{where}[{k}]", f"expected a name, got {_type(v)} ({v!r})")
    return list(raw)


def _stream(source: str, name: str, where: str) -> None:
    from concordctl.streams.spec import find_stream

    try:
        find_stream(name)
    except ConcordError as exc:
        raise _err(source, where, str(exc)) from None


def _learner(source: str, raw: Any, where: str) -> LearnerEntry:
    from concordctl.learners.registry import LEARNERS

    if isinstance(raw, str):
        raw = {"algo": raw}
    raw = _check_keys(source, raw, where, _LEARNER_KEYS, "a learner name or a mapping {algo, label, set}")
    if "algo" not in raw:
        raise _err(source, where, f"missing 'algo'; allowed learners: {', '.join(LEARNERS)}")
    algo = raw["algo"]
    if not isinstance(algo, str) or algo not in LEARNERS:
        close = difflib.get_close_matches(str(algo), list(LEARNERS), n=1)
        raise _err(source, f"{where}.algo" if isinstance(raw, dict) and len(raw) > 1 else where,
                   f"unknown learner {algo!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                   + f"; allowed: {', '.join(LEARNERS)}")
    sets = raw.get("set", {}) or {}
    if not isinstance(sets, dict) or not all(isinstance(k, str) for k in sets):
        raise _err(source, f"{where}.set", f"expected a mapping of learner settings, got {_type(sets)} ({sets!r})")
    label = raw.get("label", algo)
    if not isinstance(label, str) or not label or set(label) - _LABEL_CHARS:
        raise _err(source, f"{where}.label", f"expected a name of letters, digits, '_', '.', '-', got {label!r}")
    # the settings are checked against the learner's known keys now, not when its run starts
    from concordctl.learners.config import LearnerConfig

    try:
        LearnerConfig.from_overrides({}, "").update(dict(sets), f"{source}: field '{where}.set'")
    except ConcordError as exc:
        raise SweepError(str(exc)) from None
    return LearnerEntry(algo, label, dict(sets))


def _seeds(source: str, raw: Any) -> list[int]:
    if isinstance(raw, int) and not isinstance(raw, bool):
        if raw <= 0:
            raise _err(source, "seeds", f"a count of seeds must be positive, got {raw}")
        return list(range(raw))
    if not isinstance(raw, list) or not raw:
        raise _err(source, "seeds", f"expected a list of integers (or a count), got {_type(raw)} ({raw!r})")
    for k, s in enumerate(raw):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise _err(source, f"seeds[{k}]", f"expected a non-negative integer, got {_type(s)} ({s!r})")
    return list(raw)


def parse_sweep(data: Any, source: str, default_name: str = "sweep") -> SweepSpec:
    """Check a sweep's data (from YAML, or built from the command line); one error naming the field."""
    from concordctl.streams.spec import parse_budget

    data = _check_keys(source, data if data is not None else {}, "", _TOP_KEYS, "a mapping")
    for key in ("streams", "learners", "seeds"):
        if key not in data:
            raise _err(source, key, "missing (a sweep names its streams, learners and seeds)")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name or set(name) - _LABEL_CHARS:
        raise _err(source, "name", f"expected a name of letters, digits, '_', '.', '-', got {name!r}")
    streams = _str_list(source, data["streams"], "streams")
    for k, s in enumerate(streams):
        _stream(source, s, f"streams[{k}]")
    raw_learners = data["learners"]
    if isinstance(raw_learners, (str, dict)):
        raw_learners = [raw_learners]
    if not isinstance(raw_learners, list) or not raw_learners:
        raise _err(source, "learners", f"expected a non-empty list, got {_type(raw_learners)} ({raw_learners!r})")
    learners = [_learner(source, v, f"learners[{k}]") for k, v in enumerate(raw_learners)]
    seeds = _seeds(source, data["seeds"])
    seen: dict[str, int] = {}
    for k, e in enumerate(learners):
        if e.label in seen:
            raise _err(source, f"learners[{k}]", f"duplicate runs: learners[{seen[e.label]}] already has the label "
                       f"{e.label!r} (give one of them another 'label')")
        seen[e.label] = k
    for k, s in enumerate(seeds):
        if seeds.index(s) != k:
            raise _err(source, f"seeds[{k}]", f"duplicate runs: seed {s} is listed twice")
    for k, s in enumerate(streams):
        if streams.index(s) != k:
            raise _err(source, f"streams[{k}]", f"duplicate runs: stream {s!r} is listed twice")
    steps = data.get("steps_per_teammate")
    if steps is not None:
        steps = parse_budget(steps, "steps_per_teammate", source)
    results = data.get("results", "results")
    if not isinstance(results, str) or not results:
        raise _err(source, "results", f"expected a folder path, got {_type(results)} ({results!r})")
    rep = _check_keys(source, data.get("report", {}) or {}, "report", _REPORT_KEYS, "a mapping {out, reference}")
    out = rep.get("out")
    if out is not None and (not isinstance(out, str) or not out):
        raise _err(source, "report.out", f"expected a folder path, got {_type(out)} ({out!r})")
    reference = rep.get("reference", "concord")
    if not isinstance(reference, str):
        raise _err(source, "report.reference", f"expected a learner label, got {_type(reference)} ({reference!r})")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _err(source, "description", f"expected text, got {_type(description)}")
    return SweepSpec(name=name, source=source, streams=streams, learners=learners, seeds=seeds,
                     steps_per_teammate=steps, results=Path(results), report_out=Path(out) if out else None,
                     reference=reference, description=description)


def load_sweep(path: Optional[Path], streams: list[str] = (), algos: list[str] = (), seeds: list[str] = (),
               steps: Optional[str] = None, results: Optional[Path] = None) -> SweepSpec:
    """A sweep file, with the command line's ``--streams/--algos/--seeds`` replacing its fields (or
    making the whole sweep when there is no file)."""
    from concordctl.streams.spec import read_yaml

    if path is not None:
        if not Path(path).is_file():
            raise SweepError(f"{path}: sweep file not found")
        data = read_yaml(Path(path))
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise SweepError(f"{path}: expected a mapping at the top, got {_type(data)}")
        source, default_name = str(path), Path(path).stem
    else:
        data, source, default_name = {}, "the command line", "sweep"
    data = dict(data)

    def split(items) -> list[str]:
        return [p.strip() for item in items for p in str(item).split(",") if p.strip()]

    if streams:
        data["streams"] = split(streams)
    if algos:
        data["learners"] = split(algos)
    if seeds:
        raw = split(seeds)
        try:
            data["seeds"] = [int(s) for s in raw]
        except ValueError:
            bad = next(s for s in raw if not s.lstrip("-").isdigit())
            raise SweepError(f"--seeds: {bad!r} is not an integer (write e.g. --seeds 0,1,2)") from None
    if steps is not None:
        data["steps_per_teammate"] = steps
    if results is not None:
        data["results"] = str(results)
    if path is None:
        source = "the command line (--streams/--algos/--seeds)"
    return parse_sweep(data, source, default_name)


def expand(sweep: SweepSpec, results: Optional[Path] = None) -> list[Job]:
    """Every run of the grid, streams outermost, then learners, then seeds.  Each stream is loaded and
    resolved against its zoo here (on the driver), so the workers get teammate ids, not selectors."""
    from concordctl.runs.run import run_config, run_name
    from concordctl.streams import load_stream

    root = Path(results) if results is not None else sweep.results
    jobs, names = [], {}
    for k, stream in enumerate(sweep.streams):
        try:
            spec = load_stream(stream)
        except ConcordError as exc:
            raise _err(sweep.source, f"streams[{k}]", str(exc)) from None
        if sweep.steps_per_teammate is not None:
            spec = dataclasses.replace(spec, steps_per_teammate=sweep.steps_per_teammate)
        for j, learner in enumerate(sweep.learners):
            overrides = {**learner.overrides, "threads": 1}  # one torch thread per run, whatever the backend
            for seed in sweep.seeds:
                try:
                    config = run_config(spec, learner.algo, seed, overrides, learner.label)
                except ConcordError as exc:
                    raise _err(sweep.source, f"learners[{j}].set", str(exc)) from None
                name = run_name(spec.name, learner.label, seed)
                if name in names:
                    raise _err(sweep.source, f"streams[{k}]", f"duplicate runs: {name} comes from "
                               f"{names[name]!r} and {stream!r} (two streams with the same name)")
                names[name] = stream
                jobs.append(Job(name=name, stream=spec.name, algo=learner.algo, label=learner.label, seed=seed,
                                run_dir=root / name, config=config, zoo=Path(spec.zoo), teammates=len(spec.tasks),
                                steps_per_teammate=spec.steps_per_teammate))
    return jobs
