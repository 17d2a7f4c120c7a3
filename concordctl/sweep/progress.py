"""What the driver knows of every run, the live table a person reads, and the JSON summary."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

from rich.table import Table

ORDER = {"running": 0, "evaluating": 0, "failed": 1, "queued": 2, "interrupted": 3, "done": 4, "reused": 5}
COLOUR = {"running": "cyan", "evaluating": "cyan", "failed": "red", "queued": "dim", "done": "green",
          "reused": "green", "interrupted": "yellow"}


@dataclass
class RunState:
    name: str
    stream: str
    algo: str
    seed: int
    teammates: int
    run_dir: str
    state: str = "queued"        # queued, running, evaluating, done, reused, failed, interrupted
    teammate: int = 0            # the teammate being trained (1-based), or the last finished one
    finished_teammates: int = 0
    task_steps: int = 0
    steps_per_teammate: int = 0
    steps_per_s: Optional[float] = None
    phase: Optional[str] = None  # what follows a teammate's training, while it runs ("recogniser: training 40/500")
    node: Optional[str] = None
    pid: Optional[int] = None
    error: Optional[str] = None
    log: Optional[str] = None
    starts: list[int] = field(default_factory=list)   # the finished teammates each attempt started from
    metrics: Optional[dict] = None
    train_seconds: Optional[float] = None
    eval_seconds: Optional[float] = None
    bytes_sent: list[int] = field(default_factory=list)  # per transfer (one per teammate, then the matrix)
    started_at: Optional[float] = None
    ended_at: Optional[float] = None

    def update(self, rec: dict) -> None:
        if "pid" in rec:
            self.pid, self.node = rec["pid"], rec.get("node")
            self.starts.append(int(rec.get("start_teammate", 0)))
            self.finished_teammates = int(rec.get("start_teammate", 0))
            self.started_at = self.started_at or time.time()
        state = rec.get("state")
        if state in ("running", "evaluating"):
            self.state = state
        if "teammate" in rec:
            self.teammate = int(rec["teammate"])
        if rec.get("done_teammate"):
            self.finished_teammates = self.teammate
            self.task_steps = self.steps_per_teammate
        if "task_steps" in rec:
            self.task_steps = int(rec["task_steps"])
            self.steps_per_teammate = int(rec.get("steps_per_teammate", self.steps_per_teammate))
        if rec.get("steps_per_s") is not None:
            self.steps_per_s = float(rec["steps_per_s"])
        if "phase" in rec:
            self.phase = rec["phase"]
        if state is not None and state != "running":
            self.phase = None

    def where(self) -> str:
        if self.state in ("running", "evaluating"):
            where = f"{self.state} on {self.node}" if self.node else self.state
            return f"{where}: {self.phase}" if self.state == "running" and self.phase else where
        if self.state == "failed":
            return f"failed: {self.error or '?'}"
        return self.state

    def as_json(self) -> dict:
        d = asdict(self)
        d["run"] = d.pop("name")
        return d


def table(runs: list[RunState], title: str, limit: Optional[int] = None) -> Table:
    """The runs as a rich table, running and failed ones first; at most ``limit`` rows."""
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.state] = counts.get(r.state, 0) + 1
    caption = ", ".join(f"{n} {s}" for s, n in sorted(counts.items(), key=lambda kv: ORDER.get(kv[0], 9)))
    t = Table(title=title, caption=caption, title_justify="left", caption_justify="left")
    for col, just in (("stream", "left"), ("algo", "left"), ("seed", "right"), ("teammate", "right"),
                      ("env steps/s", "right"), ("state", "left")):
        t.add_column(col, justify=just, no_wrap=col != "state")
    shown = sorted(runs, key=lambda r: (ORDER.get(r.state, 9), r.name))
    hidden = 0
    if limit is not None and len(shown) > limit:
        hidden, shown = len(shown) - limit, shown[:limit]
    for r in shown:
        k = r.finished_teammates
        if r.state == "running":  # the teammate being trained (before its first iteration reports: the next one)
            k = max(r.teammate, min(r.finished_teammates + 1, r.teammates))
        frac = ""
        if r.state == "running" and r.steps_per_teammate:
            frac = f" ({100 * min(r.task_steps, r.steps_per_teammate) / r.steps_per_teammate:.0f}%)"
        sps = f"{r.steps_per_s:,.0f}" if r.steps_per_s is not None and r.state == "running" else ""
        t.add_row(r.stream, r.algo, str(r.seed), f"{k}/{r.teammates}{frac}", sps,
                  f"[{COLOUR.get(r.state, 'white')}]{r.where()}[/]")
    if hidden:
        t.add_row("", "", "", "", "", f"[dim]... {hidden} more[/]")
    return t


def summary(name: str, backend: str, runs: list[RunState], report: Optional[Path], interrupted: bool,
            wall_s: float) -> dict:
    by: dict[str, int] = {}
    for r in runs:
        by[r.state] = by.get(r.state, 0) + 1
    return {"sweep": name, "backend": backend, "interrupted": interrupted, "wall_seconds": wall_s,
            "counts": by, "report": str(report) if report is not None else None,
            "runs": [r.as_json() for r in runs]}
