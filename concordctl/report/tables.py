"""The paper's Table 4 (average performance) and Table 3 (forgetting, forward transfer) analogues, the
held-out teammates table (generalisation to teammates outside the stream), how well each teammate was
learned in its own turn (P_t(t)): mean ± std over seeds with Wilcoxon rank-sum marks against a
reference algorithm, as Markdown, LaTeX and CSV; and the runs' training time from state.json."""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from concordctl.evaluation.metrics import plasticity, wilcoxon_test
from concordctl.report.runs import Run

METRICS = ("average", "forgetting", "forward_transfer")
METRIC_NAMES = {"average": "Average", "forgetting": "Forg.", "forward_transfer": "F. Transfer"}
# the paper's column order (Table 4), then any other algorithm alphabetically
ALGO_ORDER = ("oracle", "ewc", "clear", "vanilla", "concord-id", "concord")
ALGO_NAMES = {"oracle": "Oracle", "ewc": "EWC", "clear": "CLEAR", "vanilla": "Vanilla", "concord-id": "Concord (ID)",
              "concord": "Concord"}
LEVEL = 0.05


def algo_name(algo: str) -> str:
    """Display name of an algorithm (the paper's spelling where it has one)."""
    return ALGO_NAMES.get(algo, algo)


def order_algos(algos) -> list[str]:
    """Algorithms in the paper's column order, unknown ones after them alphabetically."""
    algos = set(algos)
    return [a for a in ALGO_ORDER if a in algos] + sorted(algos - set(ALGO_ORDER))


@dataclass
class Cell:
    """One metric of one (stream, algorithm) group over its seeds."""

    seeds: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    mark: str = ""                     # "+", "-", "~" against the reference; "" for the reference or no test
    p_value: Optional[float] = None
    no_test: str = ""                  # why there is no mark though there is a reference ("1 seed: no test")

    @property
    def mean(self) -> Optional[float]:
        return float(np.mean(self.values)) if self.values else None

    @property
    def std(self) -> Optional[float]:
        """Sample standard deviation over seeds (ddof 1); None with fewer than two seeds."""
        return float(np.std(self.values, ddof=1)) if len(self.values) >= 2 else None

    def as_dict(self) -> dict:
        return {"seeds": self.seeds, "values": self.values, "mean": self.mean, "std": self.std, "mark": self.mark,
                "p_value": self.p_value, **({"no_test": self.no_test} if self.no_test else {})}


def mark_against(cell: Cell, ref: Cell, level: float = LEVEL) -> None:
    """Give ``cell`` its rank-sum mark against ``ref``, or, when either side has a single seed (a rank
    test of one value says nothing), no mark and ``no_test = "1 seed: no test"``."""
    if not (cell.values and ref.values):
        return
    if min(len(cell.values), len(ref.values)) < 2:
        cell.mark, cell.p_value, cell.no_test = "", None, "1 seed: no test"
        return
    cell.mark, cell.p_value = wilcoxon_test(cell.values, ref.values, True, level)


def seeds_phrase(cells) -> str:
    """How a table's cells are summarised: ``mean ± std over seeds`` where some cell has two seeds or
    more, else ``one seed: means only, no test``."""
    if any(len(c.values) >= 2 for c in cells):
        return "mean ± std over seeds"
    return "one seed: means only, no test"


@dataclass
class Summary:
    """Every group's cells: ``cells[(stream, algo)][metric]``."""

    streams: list[str]
    algos: list[str]
    reference: str
    cells: dict[tuple[str, str], dict[str, Cell]]

    def get(self, stream: str, algo: str, metric: str) -> Optional[Cell]:
        return self.cells.get((stream, algo), {}).get(metric)


def summarise(groups: dict[tuple[str, str], list[Run]], reference: str, level: float = LEVEL) -> Summary:
    """Mean, std and the rank-sum mark against ``reference`` (same stream, same metric) for every group
    of complete runs.  The reference's own cells, and streams without the reference, get no mark."""
    cells: dict[tuple[str, str], dict[str, Cell]] = {}
    for key, runs in groups.items():
        cells[key] = {}
        for metric in METRICS:
            have = [(r.seed, r.metrics[metric]) for r in runs if r.metrics.get(metric) is not None]
            cells[key][metric] = Cell(seeds=[s for s, _ in have], values=[float(v) for _, v in have])
    for (stream, algo), by_metric in cells.items():
        ref = cells.get((stream, reference))
        if algo == reference or ref is None:
            continue
        for metric, cell in by_metric.items():
            mark_against(cell, ref[metric], level)
    streams = sorted({s for s, _ in cells})
    return Summary(streams=streams, algos=order_algos(a for _, a in cells), reference=reference, cells=cells)


def _num(v: float) -> str:
    return f"{v:.2f}"


def format_cell(cell: Optional[Cell], latex: bool = False) -> str:
    """``mean ± std mark`` (``mean`` alone for one seed, with ``(1 seed: no test)`` where a test against
    the reference was not possible; a dash when there is no value)."""
    if cell is None or not cell.values:
        return "--" if latex else "—"
    std = cell.std
    note = f" ({cell.no_test})" if cell.no_test else ""
    if latex:
        text = f"${_num(cell.mean)} \\pm {_num(std)}$" if std is not None else f"${_num(cell.mean)}$"
        return text + (" $" + {"+": "+", "-": "-", "~": "\\sim"}[cell.mark] + "$" if cell.mark else "") + note
    text = f"{_num(cell.mean)} ± {_num(std)}" if std is not None else _num(cell.mean)
    return text + (f" {cell.mark}" if cell.mark else "") + note


def mark_counts(summary: Summary, algo: str, metrics=("average",)) -> str:
    """``+/-/~`` counts of an algorithm's marks over streams (the last row of the paper's Table 4)."""
    marks = [c.mark for s in summary.streams for m in metrics if (c := summary.get(s, algo, m)) is not None]
    return "/".join(str(marks.count(k)) for k in "+-~")


def _md(header: list[str], rows: list[list[str]], left: int = 1) -> str:
    """A Markdown table, the first ``left`` columns left-aligned and the others right-aligned."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * left + ["---:"] * (len(header) - left)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table4_rows(summary: Summary) -> tuple[list[str], list[list[str]]]:
    """Header and rows of Table 4: one row per stream, one column per algorithm, and the mark counts."""
    header = ["Stream"] + [algo_name(a) for a in summary.algos]
    rows = [[s] + [format_cell(summary.get(s, a, "average")) for a in summary.algos] for s in summary.streams]
    rows.append(["+/-/~"] + ["" if a == summary.reference else mark_counts(summary, a) for a in summary.algos])
    return header, rows


def table4_markdown(summary: Summary) -> str:
    return _md(*table4_rows(summary))


def table3_markdown(summary: Summary) -> str:
    """Table 3: one row per algorithm, forgetting and forward transfer per stream."""
    header = ["Algorithm"] + [f"{s} {METRIC_NAMES[m]}" for s in summary.streams for m in METRICS[1:]]
    rows = [[algo_name(a)] + [format_cell(summary.get(s, a, m)) for s in summary.streams for m in METRICS[1:]]
            for a in summary.algos]
    return _md(header, rows)


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$", "{": r"\{",
        "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def _tex_escape(text: str) -> str:
    return re.sub(r"[\\&%_#${}~^]", lambda m: _TEX[m.group()], text)


def _tex_table(caption: str, colspec: str, head: list[str], rows: list[list[str]]) -> str:
    lines = ["% written by `concordctl report`; needs \\usepackage{booktabs}", "\\begin{table}[t]", "\\centering",
             f"\\caption{{{caption}}}", f"\\begin{{tabular}}{{{colspec}}}", "\\toprule", *head, "\\midrule"]
    lines += [" & ".join(r) + " \\\\" for r in rows]
    lines += ["\\bottomrule", "\\end{tabular}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def table4_latex(summary: Summary) -> str:
    head = [" & ".join(["Stream"] + [_tex_escape(algo_name(a)) for a in summary.algos]) + " \\\\"]
    rows = [[_tex_escape(s)] + [format_cell(summary.get(s, a, "average"), latex=True) for a in summary.algos]
            for s in summary.streams]
    rows.append(["$+/-/\\sim$"] + ["" if a == summary.reference else mark_counts(summary, a)
                                        for a in summary.algos])
    caption = (f"Average coordination performance (mean $\\pm$ std over seeds). $+$, $-$, $\\sim$: significantly "
               f"better, worse, not different from {_tex_escape(algo_name(summary.reference))} (Wilcoxon rank-sum, "
               f"{LEVEL}).")
    return _tex_table(caption, "l" + "r" * len(summary.algos), head, rows)


def table3_latex(summary: Summary) -> str:
    top = " & ".join([""] + [f"\\multicolumn{{2}}{{c}}{{{_tex_escape(s)}}}" for s in summary.streams]) + " \\\\"
    sub = " & ".join(["Algorithm"] + ["Forg.", "F. Transfer"] * len(summary.streams)) + " \\\\"
    rows = [[_tex_escape(algo_name(a))] + [format_cell(summary.get(s, a, m), latex=True)
                                           for s in summary.streams for m in METRICS[1:]] for a in summary.algos]
    caption = (f"Forgetting and forward transfer (mean $\\pm$ std over seeds), marks against "
               f"{_tex_escape(algo_name(summary.reference))} (Wilcoxon rank-sum, {LEVEL}).")
    return _tex_table(caption, "l" + "rr" * len(summary.streams), [top, sub], rows)


def table_csv(summary: Summary, metrics) -> str:
    """Long CSV: one row per (stream, algo, metric) with mean, std, mark, p-value and every seed's value."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["stream", "algo", "metric", "n_seeds", "mean", "std", "mark", "p_value", "seeds", "values"])
    for s in summary.streams:
        for a in summary.algos:
            for m in metrics:
                c = summary.get(s, a, m)
                if c is None:
                    continue
                w.writerow([s, a, m, len(c.values), _opt(c.mean), _opt(c.std), c.mark, _opt(c.p_value, 6),
                            ";".join(map(str, c.seeds)), ";".join(f"{v:.6g}" for v in c.values)])
    return buf.getvalue()


def per_seed_csv(groups: dict[tuple[str, str], list[Run]]) -> str:
    """One row per complete run: stream, algo, seed, run folder and its three metrics."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["stream", "algo", "seed", "run", *METRICS])
    for (s, a) in sorted(groups):
        for r in groups[(s, a)]:
            w.writerow([s, a, r.seed, r.name, *(_opt(r.metrics.get(m), 6) for m in METRICS)])
    return buf.getvalue()


HELDOUT_MEAN = "mean over held-out teammates"


@dataclass
class HeldOut:
    """Generalisation to held-out teammates (matrix.json ``extra``): per stream, the return with each
    extra teammate at the final checkpoint, ``cells[(stream, algo)][teammate]``, and per (stream, algo)
    the mean over held-out teammates, ``means[(stream, algo)]``: each seed's mean over
    ``mean_teammates[stream]`` (those every run of the stream with an ``extra`` was evaluated with, so
    that the means of different algorithms and seeds cover the same teammates), then over seeds."""

    streams: list[str]                         # streams with at least one held-out teammate
    teammates: dict[str, list[str]]            # per stream, the union over its complete runs
    mean_teammates: dict[str, list[str]]       # per stream, the teammates the mean row covers
    algos: list[str]
    reference: str
    cells: dict[tuple[str, str], dict[str, Cell]]
    means: dict[tuple[str, str], Cell]

    def get(self, stream: str, algo: str, teammate: str) -> Optional[Cell]:
        return self.cells.get((stream, algo), {}).get(teammate)

    def mean(self, stream: str, algo: str) -> Optional[Cell]:
        return self.means.get((stream, algo))

    def rows(self, stream: str) -> list[tuple[str, dict[str, Optional[Cell]]]]:
        """``(label, {algo: cell})`` per held-out teammate of ``stream``, then the mean row."""
        out = [(t, {a: self.get(stream, a, t) for a in self.algos}) for t in self.teammates[stream]]
        return out + [(HELDOUT_MEAN, {a: self.mean(stream, a) for a in self.algos})]

    def to_json(self) -> list[dict]:
        return [{"stream": s, "teammates": self.teammates[s], "mean_teammates": self.mean_teammates[s],
                 "algos": {a: {"teammates": {t: self.get(s, a, t).as_dict() for t in self.teammates[s]},
                               "mean": self.mean(s, a).as_dict()}
                           for a in self.algos if (s, a) in self.cells}} for s in self.streams]


def summarise_heldout(groups: dict[tuple[str, str], list[Run]], reference: str, level: float = LEVEL) -> HeldOut:
    """The held-out teammates table from the complete runs' ``extra`` rows: the final checkpoint's value
    (the last column, P_j(N)) per seed, mean, std and the rank-sum mark against ``reference`` (same stream,
    same teammate), as :func:`summarise` does.  Teammates are the union over a stream's runs, in the order
    they first appear; an algorithm without a value for a teammate has an empty cell.  The mean row
    averages each seed over the teammates that every run of the stream with held-out values has."""
    def finals(r: Run) -> dict[str, float]:
        if r.extra_P is None:
            return {}
        return {t: float(r.extra_P[j, -1]) for j, t in enumerate(r.extra_teammates) if np.isfinite(r.extra_P[j, -1])}

    final = {id(r): finals(r) for runs in groups.values() for r in runs}
    teammates: dict[str, list[str]] = {}
    common: dict[str, list[str]] = {}
    for (stream, _), runs in sorted(groups.items()):
        for r in runs:
            f = final[id(r)]
            if not f:
                continue
            union = teammates.setdefault(stream, [])
            union += [t for t in f if t not in union]
            common[stream] = [t for t in common.get(stream, list(f)) if t in f]
    cells: dict[tuple[str, str], dict[str, Cell]] = {}
    means: dict[tuple[str, str], Cell] = {}
    for (stream, algo), runs in groups.items():
        if stream not in teammates:
            continue
        cells[(stream, algo)] = {t: Cell(seeds=[r.seed for r in runs if t in final[id(r)]],
                                         values=[final[id(r)][t] for r in runs if t in final[id(r)]])
                                 for t in teammates[stream]}
        with_all = [r for r in runs if final[id(r)] and common[stream]]
        means[(stream, algo)] = Cell(seeds=[r.seed for r in with_all],
                                     values=[float(np.mean([final[id(r)][t] for t in common[stream]]))
                                             for r in with_all])
    for (stream, algo), by_teammate in cells.items():
        if algo == reference or (stream, reference) not in cells:
            continue
        ref = cells[(stream, reference)]
        pairs = [(cell, ref[t]) for t, cell in by_teammate.items()]
        for cell, ref_cell in pairs + [(means[(stream, algo)], means[(stream, reference)])]:
            mark_against(cell, ref_cell, level)
    return HeldOut(streams=sorted(teammates), teammates=teammates, mean_teammates=common,
                   algos=order_algos(a for _, a in cells), reference=reference, cells=cells, means=means)


def heldout_cell(cell: Optional[Cell], latex: bool = False) -> str:
    """:func:`format_cell`, but ``n/a`` where the algorithm has no value for the teammate."""
    return "n/a" if cell is None or not cell.values else format_cell(cell, latex)


def heldout_markdown(h: HeldOut) -> str:
    """One row per (stream, held-out teammate) and a mean row per stream, one column per algorithm."""
    header = ["Stream", "Teammate"] + [algo_name(a) for a in h.algos]
    rows = [[s, label] + [heldout_cell(by_algo[a]) for a in h.algos] for s in h.streams
            for label, by_algo in h.rows(s)]
    return _md(header, rows, left=2)


def heldout_latex(h: HeldOut) -> str:
    head = [" & ".join(["Stream", "Teammate"] + [_tex_escape(algo_name(a)) for a in h.algos]) + " \\\\"]
    rows = [[_tex_escape(s), _tex_escape(label)] + [heldout_cell(by_algo[a], latex=True) for a in h.algos]
            for s in h.streams for label, by_algo in h.rows(s)]
    caption = (f"Generalisation to held-out teammates: return at the final checkpoint (mean $\\pm$ std over "
               f"seeds), marks against {_tex_escape(algo_name(h.reference))} (Wilcoxon rank-sum, {LEVEL}).")
    return _tex_table(caption, "ll" + "r" * len(h.algos), head, rows)


def heldout_csv(h: HeldOut) -> str:
    """Long CSV: one row per (stream, teammate, algo), the mean row as teammate ``mean over held-out
    teammates``, with mean, std, mark, p-value and every seed's value."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["stream", "teammate", "algo", "n_seeds", "mean", "std", "mark", "p_value", "seeds", "values"])
    for s in h.streams:
        for label, by_algo in h.rows(s):
            for a in h.algos:
                c = by_algo[a]
                if c is None:
                    continue
                w.writerow([s, label, a, len(c.values), _opt(c.mean), _opt(c.std), c.mark, _opt(c.p_value, 6),
                            ";".join(map(str, c.seeds)), ";".join(f"{v:.6g}" for v in c.values)])
    return buf.getvalue()


def _opt(v: Optional[float], digits: int = 4) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


@dataclass
class Plasticity:
    """Learning each teammate in its own turn.  Per (stream, algo): ``means``, each seed's mean over the
    teammates of ``P_t(t)`` (the diagonal), with its rank-sum mark against the reference; ``own`` and
    ``final``, per teammate, ``P_t(t)`` and ``P_t(N)`` over seeds.  Only runs with one checkpoint per
    teammate (a square P) count; ``left_out`` names the others (e.g. a one-checkpoint multi-task run)."""

    streams: list[str]
    teammates: dict[str, list[str]]            # per stream, in stream order (union over its algorithms)
    algos: list[str]
    reference: str
    means: dict[tuple[str, str], Cell]
    own: dict[tuple[str, str], dict[str, Cell]]
    final: dict[tuple[str, str], dict[str, Cell]]
    left_out: list[str] = field(default_factory=list)

    def to_json(self) -> list[dict]:
        return [{"stream": s, "teammates": self.teammates[s],
                 "algos": {a: {"mean": self.means[(s, a)].as_dict(),
                               "own_turn": {t: c.as_dict() for t, c in self.own[(s, a)].items()},
                               "final": {t: c.as_dict() for t, c in self.final[(s, a)].items()}}
                           for a in self.algos if (s, a) in self.means}} for s in self.streams]


def summarise_plasticity(groups: dict[tuple[str, str], list[Run]], reference: str,
                         level: float = LEVEL) -> Plasticity:
    """P_t(t) of every complete run with a square P: the per-seed mean over teammates (marked against
    ``reference`` in the same stream, as :func:`summarise` does) and, per teammate, its own-turn and
    final values.  A NaN cell leaves that seed out of the teammate's cell and of the mean."""
    means: dict[tuple[str, str], Cell] = {}
    own: dict[tuple[str, str], dict[str, Cell]] = {}
    final: dict[tuple[str, str], dict[str, Cell]] = {}
    teammates: dict[str, list[str]] = {}
    left_out: list[str] = []
    for (stream, algo), runs in sorted(groups.items()):
        square = [r for r in runs if r.P is not None and r.P.shape[0] == r.P.shape[1]]
        left_out += [r.name for r in runs if all(r is not q for q in square)]
        if not square:
            continue
        names = teammates.setdefault(stream, [])
        names += [t for t in square[0].teammates if t not in names]
        have = [(r.seed, plasticity(r.P)) for r in square]
        means[(stream, algo)] = Cell(seeds=[sd for sd, v in have if math.isfinite(v)],
                                     values=[v for _, v in have if math.isfinite(v)])
        own[(stream, algo)], final[(stream, algo)] = {}, {}
        for i, t in enumerate(square[0].teammates):
            for out, col in ((own, i), (final, -1)):
                vals = [(r.seed, float(r.P[i, col])) for r in square if np.isfinite(r.P[i, col])]
                out[(stream, algo)][t] = Cell(seeds=[sd for sd, _ in vals], values=[v for _, v in vals])
    for (stream, algo), cell in means.items():
        if algo != reference and (stream, reference) in means:
            mark_against(cell, means[(stream, reference)], level)
    return Plasticity(streams=sorted(teammates), teammates=teammates, algos=order_algos(a for _, a in means),
                      reference=reference, means=means, own=own, final=final, left_out=left_out)


def plasticity_markdown(p: Plasticity) -> str:
    """The mean P_t(t) per stream and algorithm (one row per stream), then per stream one row per
    teammate with ``own turn / after the stream`` (means over seeds)."""
    header = ["Stream"] + [algo_name(a) for a in p.algos]
    out = _md(header, [[s] + [format_cell(p.means.get((s, a))) for a in p.algos] for s in p.streams])
    for s in p.streams:
        algos = [a for a in p.algos if (s, a) in p.means]
        rows = []
        for t in p.teammates[s]:
            row = [t]
            for a in algos:
                o, f = p.own[(s, a)].get(t), p.final[(s, a)].get(t)
                row.append(f"{_cell_mean(o)} / {_cell_mean(f)}")
            rows.append(row)
        out += f"\n{s}, per teammate: own turn P_t(t) / after the stream P_t(N), mean over seeds\n\n"
        out += _md(["Teammate"] + [algo_name(a) for a in algos], rows)
    return out


def _cell_mean(cell: Optional[Cell]) -> str:
    return "—" if cell is None or not cell.values else f"{cell.mean:.1f}"


def plasticity_csv(p: Plasticity, groups: dict[tuple[str, str], list[Run]]) -> str:
    """Long CSV: one row per (stream, algo, seed, teammate) with P_t(t) and P_t(N) (empty where NaN)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["stream", "algo", "seed", "run", "teammate", "own_turn", "final"])
    for (s, a) in sorted(groups):
        if (s, a) not in p.means:
            continue
        for r in groups[(s, a)]:
            if r.P.shape[0] != r.P.shape[1]:
                continue
            for i, t in enumerate(r.teammates):
                w.writerow([s, a, r.seed, r.name, t, _opt(float(r.P[i, i]), 6), _opt(float(r.P[i, -1]), 6)])
    return buf.getvalue()


def _seconds(state: dict) -> dict[str, float]:
    sec = state.get("seconds")
    if not isinstance(sec, dict):
        return {}
    return {k: float(v) for k, v in sec.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def _timed(runs: list[Run]) -> tuple[list[Run], list[str]]:
    """The trained runs whose ``state.json`` records their time (by name; a run evaluated ``--as``
    another learner is the same training, so it is left out) and the parts of their ``seconds``
    in the order they first appear, ``total`` last."""
    timed = sorted((r for r in runs if not r.evaluated_as and _seconds(r.state).get("total")), key=lambda r: r.name)
    parts: list[str] = []
    for r in timed:
        parts += [k for k in _seconds(r.state) if k not in parts and k != "total"]
    return timed, parts + ["total"]


def _machines(r: Run) -> str:
    got = r.state.get("machines") or []
    return "; ".join(map(str, got)) if isinstance(got, list) else str(got)


def throughput_rows(runs: list[Run]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the training-time table, one row per timed run (:func:`_timed`): env steps,
    env steps/s over the whole run, wall time, the seconds of each part (``state.json`` ``seconds``:
    rollout, critic, actor, what follows each teammate, ...) and, where any run records them
    (``state.json`` ``machines``, since 2026-12-24), the machines it trained on."""
    timed, parts = _timed(runs)
    parts = parts[:-1]
    with_machine = any(_machines(r) for r in timed)
    header = (["run", "env steps", "env steps/s", "wall time"] + [f"{k} (s)" for k in parts]
              + (["machine"] if with_machine else []))
    rows = []
    for r in timed:
        sec, st = _seconds(r.state), r.state
        steps, sps = st.get("total_steps"), st.get("steps_per_s")
        rows.append([f"`{r.name}`", f"{steps:,}" if isinstance(steps, int) else "",
                     f"{sps:,.0f}" if isinstance(sps, (int, float)) else "", _wall(sec["total"])]
                    + [f"{sec[k]:,.0f}" if k in sec else "" for k in parts]
                    + ([_machines(r)] if with_machine else []))
    return header, rows


def _wall(seconds: float) -> str:
    """``1 h 07 min`` (to the minute) from an hour on, ``35 min 55 s`` below it."""
    if seconds >= 3600:
        m = round(seconds / 60)
        return f"{m // 60} h {m % 60:02d} min"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m} min {s:02d} s"


def throughput_markdown(runs: list[Run]) -> str:
    header, rows = throughput_rows(runs)
    return _md(header, rows) if rows else ""


def throughput_csv(runs: list[Run]) -> str:
    """One row per timed run: run, stream, algo, seed, total_steps, steps_per_s, machines, then each
    part's seconds (``seconds_<part>``, empty where the run has no such part)."""
    timed, parts = _timed(runs)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run", "stream", "algo", "seed", "total_steps", "steps_per_s", "machines"]
               + [f"seconds_{k}" for k in parts])
    for r in timed:
        sec, st = _seconds(r.state), r.state
        sps = st.get("steps_per_s")
        w.writerow([r.name, r.stream, r.algo, r.seed, st.get("total_steps", ""),
                    _opt(float(sps), 1) if isinstance(sps, (int, float)) else "", _machines(r)]
                   + [_opt(sec.get(k), 3) for k in parts])
    return buf.getvalue()
