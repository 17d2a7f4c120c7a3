"""Reading run folders (docs/run-format.md) for the report: the evaluation matrix, progress, curves
and embeddings, each checked with errors that name the file and the field."""

from __future__ import annotations

import glob
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from concordctl.errors import ConcordError
from concordctl.evaluation.metrics import all_metrics, max_forgetting_per_teammate
from concordctl.runs.runfolder import AS_PREFIX, eval_dir

MATRIX_FORMAT = "concordctl-eval-matrix"
MATRIX_VERSION = 1
_RUN_NAME = re.compile(r"^(?P<stream>.+?)__(?P<algo>.+)__s(?P<seed>\d+)$")


@dataclass
class Run:
    """One run folder: where it is, what it is, and (when complete) its matrix and metrics."""

    path: Path
    name: str
    stream: str
    algo: str
    seed: Optional[int]
    complete: bool
    reason: str = ""                     # why it is incomplete
    teammates: list[str] = field(default_factory=list)
    checkpoints: list[int] = field(default_factory=list)
    P: Optional[np.ndarray] = None       # [teammates, checkpoints], NaN where missing
    metric: str = "sparse_return"
    metrics: dict[str, Optional[float]] = field(default_factory=dict)
    max_forgetting: Optional[np.ndarray] = None
    extra_teammates: list[str] = field(default_factory=list)   # held-out teammates (matrix.json 'extra')
    extra_P: Optional[np.ndarray] = None  # [extra teammates, checkpoints], NaN where missing
    evaluated_as: str = ""               # `eval matrix --as` (eval/as-<learner>/): the learner it was evaluated as
    state: dict = field(default_factory=dict)  # state.json as written by `train` ({} when absent)

    @property
    def eval_dir(self) -> Path:
        return eval_dir(self.path, self.evaluated_as or None)

    @property
    def matrix_path(self) -> Path:
        return self.eval_dir / "matrix.json"


def read_json(path: Path) -> Any:
    """A JSON file's content; ConcordError naming the file (and line) when it is not valid JSON."""
    from concordctl.fileio import read_json as read

    return read(path)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_matrix(path: Path, data: Any) -> dict:
    """Check a matrix.json object; returns the fields the report uses (P as a float array, NaN for null)."""
    def bad(fld: str, why: str) -> ConcordError:
        return ConcordError(f"{path}: field '{fld}' {why}")

    if not isinstance(data, dict):
        raise ConcordError(f"{path}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != MATRIX_FORMAT:
        raise bad("format", f"is {data.get('format')!r}, expected {MATRIX_FORMAT!r}")
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version > MATRIX_VERSION:
        raise bad("version", f"is {version!r}; this concordctl reads version {MATRIX_VERSION}")
    for key in ("stream", "algo"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise bad(key, "is missing or not a non-empty string")
    seed = data.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise bad("seed", f"is {seed!r}, expected an integer")
    teammates, checkpoints = data.get("teammates"), data.get("checkpoints")
    if not isinstance(teammates, list) or not teammates or not all(isinstance(t, str) for t in teammates):
        raise bad("teammates", "is missing or not a non-empty list of strings")
    if (not isinstance(checkpoints, list) or not checkpoints
            or not all(isinstance(c, int) and not isinstance(c, bool) for c in checkpoints)):
        raise bad("checkpoints", "is missing or not a non-empty list of integers")
    if not isinstance(data.get("complete"), bool):
        raise bad("complete", f"is {data.get('complete')!r}, expected true or false")
    rows = data.get("P")
    if not isinstance(rows, list) or len(rows) != len(teammates):
        n = len(rows) if isinstance(rows, list) else type(rows).__name__
        raise bad("P", f"has {n} rows, expected {len(teammates)} (one per teammate)")
    P = _matrix_rows(rows, len(checkpoints), "P", data["complete"], bad)
    metric = data.get("metric", "sparse_return")
    if not isinstance(metric, str):
        raise bad("metric", f"is {metric!r}, expected a string")
    missing = data.get("missing_checkpoints", [])
    extra_teammates, extra_P = _parse_extra(data, len(checkpoints), bad)
    return {"stream": data["stream"], "algo": data["algo"], "seed": seed, "teammates": teammates,
            "checkpoints": checkpoints, "P": P, "complete": data["complete"], "metric": metric,
            "missing": missing if isinstance(missing, list) else [], "extra_teammates": extra_teammates,
            "extra_P": extra_P}


def _matrix_rows(rows: list, n_checkpoints: int, field: str, complete: bool, bad) -> np.ndarray:
    """Rows of P (one value per checkpoint, null only in an incomplete matrix) as a float array, NaN for null."""
    P = np.full((len(rows), n_checkpoints), np.nan)
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != n_checkpoints:
            n = len(row) if isinstance(row, list) else type(row).__name__
            raise bad(f"{field}[{i}]", f"has {n} values, expected {n_checkpoints} (one per checkpoint)")
        for t, v in enumerate(row):
            if v is None:
                if complete:
                    raise bad(f"{field}[{i}][{t}]", "is null but 'complete' is true")
            elif _number(v):
                P[i, t] = float(v)
            else:
                raise bad(f"{field}[{i}][{t}]", f"is {v!r}, expected a finite number or null")
    return P


def _parse_extra(data: dict, n_checkpoints: int, bad) -> tuple[list[str], Optional[np.ndarray]]:
    """The optional ``extra`` object (teammates outside the stream, ``concordctl eval matrix --extra``):
    ``teammates`` (distinct strings), ``P`` one row per teammate and one value per checkpoint (null only
    where a checkpoint is missing), ``episodes`` (when present) every episode's return in the same shape."""
    if "extra" not in data or data["extra"] is None:
        return [], None
    extra = data["extra"]
    if not isinstance(extra, dict):
        raise bad("extra", f"is {type(extra).__name__}, expected an object with 'teammates', 'P' and 'episodes'")
    teammates = extra.get("teammates")
    if not isinstance(teammates, list) or not all(isinstance(t, str) and t for t in teammates):
        raise bad("extra.teammates", "is missing or not a list of non-empty strings")
    dup = sorted({t for t in teammates if teammates.count(t) > 1})
    if dup:
        raise bad("extra.teammates", f"lists {', '.join(repr(t) for t in dup)} more than once")
    rows = extra.get("P")
    if not isinstance(rows, list) or len(rows) != len(teammates):
        n = len(rows) if isinstance(rows, list) else type(rows).__name__
        raise bad("extra.P", f"has {n} rows, expected {len(teammates)} (one per extra teammate)")
    P = _matrix_rows(rows, n_checkpoints, "extra.P", data["complete"], bad)
    episodes = extra.get("episodes")
    if episodes is not None:
        if not isinstance(episodes, list) or len(episodes) != len(teammates):
            n = len(episodes) if isinstance(episodes, list) else type(episodes).__name__
            raise bad("extra.episodes", f"has {n} rows, expected {len(teammates)} (one per extra teammate)")
        for j, row in enumerate(episodes):
            if not isinstance(row, list) or len(row) != n_checkpoints:
                n = len(row) if isinstance(row, list) else type(row).__name__
                raise bad(f"extra.episodes[{j}]", f"has {n} entries, expected {n_checkpoints} (one per checkpoint)")
            for t, ep in enumerate(row):
                if ep is not None and (not isinstance(ep, list) or not all(_number(v) for v in ep)):
                    raise bad(f"extra.episodes[{j}][{t}]", "is not a list of finite numbers or null")
    return (list(teammates), P) if teammates else ([], None)


def _name_parts(path: Path) -> tuple[str, str, Optional[int]]:
    m = _RUN_NAME.match(path.name)
    if m is None:
        return path.name, "?", None
    return m["stream"], m["algo"], int(m["seed"])


def is_run_folder(path: Path) -> bool:
    """A folder that ``concordctl train`` / ``eval`` wrote (any of its files is there)."""
    return path.is_dir() and any((path / f).exists() for f in ("config.json", "state.json", "eval", "checkpoints"))


def load_run(path: Path, evaluated_as: str = "") -> Run:
    """One run: complete when ``eval/matrix.json`` exists with ``complete: true`` (and ``state.json``,
    if present, says training finished); otherwise an incomplete Run with the reason.  With
    ``evaluated_as``, the run's checkpoints evaluated as that learner (``eval/as-<learner>/matrix.json``)."""
    stream, algo, seed = _name_parts(path)
    if evaluated_as:
        algo = evaluated_as
    state_path = path / "state.json"
    state_reason, state = "", {}
    if state_path.exists():
        state = read_json(state_path)
        if not isinstance(state, dict) or not isinstance(state.get("complete"), bool):
            raise ConcordError(f"{state_path}: field 'complete' is missing or not true/false")
        if not state["complete"]:
            state_reason = (f"training stopped after {state.get('finished_tasks', '?')} of "
                            f"{state.get('total_tasks', '?')} tasks (state.json)")
    run = Run(path=path, name=path.name + (f" (as {evaluated_as})" if evaluated_as else ""), stream=stream,
              algo=algo, seed=seed, complete=False, evaluated_as=evaluated_as,
              state=state)
    if not run.matrix_path.exists():
        run.reason = state_reason or "no eval/matrix.json (run `concordctl eval matrix`)"
        return run
    m = parse_matrix(run.matrix_path, read_json(run.matrix_path))
    run.stream, run.algo, run.seed = m["stream"], m["algo"], m["seed"]
    run.teammates, run.checkpoints, run.P, run.metric = m["teammates"], m["checkpoints"], m["P"], m["metric"]
    run.extra_teammates, run.extra_P = m["extra_teammates"], m["extra_P"]
    if not m["complete"]:
        gone = ", ".join(str(c) for c in m["missing"]) or "?"
        run.reason = f"matrix.json is incomplete (missing checkpoints: {gone})"
        return run
    if state_reason:
        run.reason = state_reason
        return run
    run.complete = True
    run.metrics = all_metrics(run.P)
    run.max_forgetting = max_forgetting_per_teammate(run.P)
    return run


def find_runs(patterns: Sequence[str], exclude: Optional[Path] = None) -> tuple[list[Run], list[Path]]:
    """Runs matched by the glob ``patterns`` (sorted, each folder once) and the matched folders that are
    not run folders.  ConcordError naming a pattern that matches nothing, or if no run is found."""
    runs, ignored, seen = [], [], set()
    exclude_abs = exclude.resolve() if exclude is not None else None
    for pattern in patterns:
        hits = sorted(Path(p) for p in glob.glob(os.path.expanduser(pattern)))
        if not hits:
            raise ConcordError(f"--runs {pattern!r} matches no file or folder")
        for hit in hits:
            key = hit.resolve()
            if key in seen or key == exclude_abs:
                continue
            seen.add(key)
            if is_run_folder(hit):
                runs.append(load_run(hit))
                # the same checkpoints evaluated as another learner (`eval matrix --as`): a run of that learner
                runs += [load_run(hit, d.name[len(AS_PREFIX):]) for d in sorted(eval_dir(hit).glob(AS_PREFIX + "*"))
                         if (d / "matrix.json").is_file()]
            else:
                ignored.append(hit)
    if not runs:
        raise ConcordError(f"--runs {', '.join(repr(p) for p in patterns)} matches no run folder "
                           "(results/<stream>__<algo>__s<seed>/ with config.json, state.json or eval/)")
    done: dict[tuple, Path] = {}
    for r in runs:
        if r.complete:
            key = (r.stream, r.algo, r.seed)
            if key in done:
                raise ConcordError(f"{r.matrix_path}: stream {r.stream!r}, algo {r.algo!r}, seed {r.seed} is also "
                                   f"in {done[key] / 'eval' / 'matrix.json'}")
            done[key] = r.path
    return runs, ignored


def read_curves(path: Path) -> list[dict]:
    """``curves.jsonl`` rows with ``task``, ``teammate``, ``total_steps`` and ``train_return`` (rows whose
    return is null are skipped); ConcordError naming the file, line and field otherwise."""
    rows = []
    from concordctl.fileio import read_text

    for lineno, line in enumerate(read_text(path, "curves file").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ConcordError(f"{path}: line {lineno} is not valid JSON ({exc.msg})") from None
        if not isinstance(row, dict):
            raise ConcordError(f"{path}: line {lineno} is not a JSON object")
        for key in ("task", "total_steps"):
            if not _number(row.get(key)):
                raise ConcordError(f"{path}: line {lineno}, field '{key}' is {row.get(key)!r}, expected a number")
        ret = row.get("train_return")
        if ret is None:
            continue
        if not _number(ret):
            raise ConcordError(f"{path}: line {lineno}, field 'train_return' is {ret!r}, expected a number or null")
        rows.append({"task": int(row["task"]), "teammate": str(row.get("teammate", row["task"])),
                     "total_steps": float(row["total_steps"]), "train_return": float(ret)})
    return rows


def read_embeddings(path: Path) -> dict:
    """``eval/embeddings.json`` as ``{"teammates", "learned" [N, d], "predicted" [M, d], "predicted_teammate" [M]}``
    (``N`` the stream's teammates, the first of ``teammates``; the others are held-out rows);
    ConcordError naming the file and field when malformed."""
    data = read_json(path)

    def bad(fld: str, why: str) -> ConcordError:
        return ConcordError(f"{path}: field '{fld}' {why}")

    if not isinstance(data, dict):
        raise ConcordError(f"{path}: expected a JSON object")
    teammates = data.get("teammates")
    if not isinstance(teammates, list) or not all(isinstance(t, str) for t in teammates):
        raise bad("teammates", "is missing or not a list of strings")
    learned = data.get("learned")
    # one learned embedding per stream teammate, which come first; the teammates after them are the
    # held-out rows of ``eval.extra`` (recognised, so in ``predicted``, but never learned)
    if (not isinstance(learned, list) or not 1 <= len(learned) <= len(teammates)
            or not all(isinstance(z, list) and z and all(_number(v) for v in z) for z in learned)):
        raise bad("learned", f"must hold 1 to {len(teammates)} lists of numbers (one embedding per stream "
                  "teammate, the first teammates)")
    dim = len(learned[0]) if learned else 0
    if any(len(z) != dim for z in learned):
        raise bad("learned", "has embeddings of different lengths")
    predicted = data.get("predicted", [])
    if not isinstance(predicted, list):
        raise bad("predicted", "is not a list")
    zs, who = [], []
    for k, p in enumerate(predicted):
        if not isinstance(p, dict):
            raise bad(f"predicted[{k}]", "is not an object")
        tm, z = p.get("teammate"), p.get("z")
        if not isinstance(tm, int) or isinstance(tm, bool) or not 0 <= tm < len(teammates):
            raise bad(f"predicted[{k}].teammate", f"is {tm!r}, expected an index below {len(teammates)}")
        if not isinstance(z, list) or len(z) != dim or not all(_number(v) for v in z):
            raise bad(f"predicted[{k}].z", f"must be {dim} numbers")
        zs.append(z)
        who.append(tm)
    return {"teammates": teammates, "learned": np.asarray(learned, dtype=float).reshape(len(learned), dim),
            "predicted": np.asarray(zs, dtype=float).reshape(len(zs), dim), "predicted_teammate": np.asarray(who, int)}
