"""``build_report``: run folders in, tables, figures and ``report.md`` out (docs/report.md)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from concordctl.errors import ConcordError
from concordctl.report import tables
from concordctl.fileio import write_text
from concordctl.report.runs import Run, find_runs, read_curves, read_embeddings
from concordctl.report.tables import METRICS, HeldOut, Plasticity, Summary, algo_name


@dataclass
class Report:
    """What ``build_report`` found and wrote (paths are inside ``out``)."""

    out: Path
    patterns: list[str]
    reference: str
    runs: list[Run]
    ignored: list[Path]
    groups: dict[tuple[str, str], list[Run]]
    summary: Summary
    heldout: Optional[HeldOut] = None    # None when no complete run has held-out teammates (matrix.json 'extra')
    plasticity: Optional[Plasticity] = None  # P_t(t); None when no complete run has a square P
    files: dict[str, list[Path]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def report_md(self) -> Path:
        return self.out / "report.md"

    @property
    def incomplete(self) -> list[Run]:
        return [r for r in self.runs if not r.complete]

    def to_json(self) -> dict:
        """One JSON-able object: groups with per-seed metrics and their summary, incomplete runs, paths."""
        groups = []
        for (stream, algo), runs in sorted(self.groups.items()):
            groups.append({
                "stream": stream, "algo": algo, "seeds": [r.seed for r in runs],
                "runs": [str(r.path) for r in runs],
                "per_seed": [{"seed": r.seed, "run": str(r.path), **r.metrics,
                              "max_forgetting_per_teammate": _nan_none(r.max_forgetting),
                              "heldout_final": _heldout_final(r)} for r in runs],
                "metrics": {m: self.summary.get(stream, algo, m).as_dict() for m in METRICS}})
        return {"report": str(self.report_md), "out": str(self.out), "reference": self.reference,
                "patterns": self.patterns, "groups": groups,
                "heldout": self.heldout.to_json() if self.heldout is not None else [],
                "plasticity": self.plasticity.to_json() if self.plasticity is not None else [],
                "incomplete": [{"run": r.name, "path": str(r.path), "stream": r.stream, "algo": r.algo,
                                "seed": r.seed, "reason": r.reason} for r in self.incomplete],
                "ignored": [str(p) for p in self.ignored], "notes": self.notes,
                "files": {k: [str(p) for p in v] for k, v in self.files.items()}}


def _nan_none(a: Optional[np.ndarray]) -> Optional[list]:
    return None if a is None else [None if not np.isfinite(v) else float(v) for v in a]


def _heldout_final(r: Run) -> dict[str, Optional[float]]:
    """Per held-out teammate of a run, its value at the final checkpoint (None where missing)."""
    if r.extra_P is None:
        return {}
    return {t: (float(v) if np.isfinite(v) else None) for t, v in zip(r.extra_teammates, r.extra_P[:, -1])}


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "x"


def group_runs(runs: Sequence[Run]) -> dict[tuple[str, str], list[Run]]:
    """Complete runs by (stream, algo), seeds ascending; the seeds of a group must share teammates and
    checkpoints (ConcordError naming the file and field otherwise)."""
    groups: dict[tuple[str, str], list[Run]] = {}
    for r in sorted((r for r in runs if r.complete), key=lambda r: (r.stream, r.algo, r.seed)):
        groups.setdefault((r.stream, r.algo), []).append(r)
    for key, members in groups.items():
        first = members[0]
        for r in members[1:]:
            for fld in ("teammates", "checkpoints"):
                if getattr(r, fld) != getattr(first, fld):
                    raise ConcordError(f"{r.matrix_path}: field '{fld}' differs from {first.matrix_path} "
                                       f"(same stream {key[0]!r} and algo {key[1]!r})")
    return groups


def build_report(patterns: Sequence[str], out: Path = Path("results/report"), reference: str = "concord") -> Report:
    """Read the runs matched by ``patterns`` and write the tables, figures and ``report.md`` into ``out``."""
    runs, ignored = find_runs(patterns, exclude=out)
    groups = group_runs(runs)
    summary = tables.summarise(groups, reference)
    heldout = tables.summarise_heldout(groups, reference)
    plast = tables.summarise_plasticity(groups, reference)
    rep = Report(out=out, patterns=list(patterns), reference=reference, runs=runs, ignored=ignored, groups=groups,
                 summary=summary, heldout=heldout if heldout.streams else None,
                 plasticity=plast if plast.streams else None)
    if not groups:
        rep.notes.append("No complete run: nothing to tabulate or plot.")
    else:
        if reference not in summary.algos:
            rep.notes.append(f"The reference algorithm {reference!r} has no complete run: no significance marks.")
        inputs = _read_inputs(rep)  # every file read (and checked) before anything is written
        _write_tables(rep)
        _write_figures(rep, inputs)
    write_text(rep.report_md, _markdown(rep))
    rep.files["report"] = [rep.report_md]
    return rep


def _write_tables(rep: Report) -> None:
    s, out = rep.summary, rep.out
    rep.files["tables"] = [
        write_text(out / "table4.md", tables.table4_markdown(s)),
        write_text(out / "table4.tex", tables.table4_latex(s)),
        write_text(out / "table4.csv", tables.table_csv(s, ("average",))),
        write_text(out / "table3.md", tables.table3_markdown(s)),
        write_text(out / "table3.tex", tables.table3_latex(s)),
        write_text(out / "table3.csv", tables.table_csv(s, ("forgetting", "forward_transfer"))),
        write_text(out / "per_seed.csv", tables.per_seed_csv(rep.groups)),
    ]
    p, trained = rep.plasticity, _trained(rep)
    rep.files["plasticity"] = [] if p is None else [
        write_text(out / "plasticity.md", tables.plasticity_markdown(p)),
        write_text(out / "plasticity.csv", tables.plasticity_csv(p, rep.groups)),
    ]
    timed = tables.throughput_markdown(trained)
    rep.files["throughput"] = [] if not timed else [
        write_text(out / "throughput.md", timed),
        write_text(out / "throughput.csv", tables.throughput_csv(trained)),
    ]
    h = rep.heldout
    rep.files["heldout"] = [] if h is None else [
        write_text(out / "heldout.md", tables.heldout_markdown(h)),
        write_text(out / "heldout.tex", tables.heldout_latex(h)),
        write_text(out / "heldout.csv", tables.heldout_csv(h)),
    ]


def _trained(rep: Report) -> list[Run]:
    """The complete runs of the report's groups (a run evaluated ``--as`` another learner included; the
    training-time table leaves it out, as it is the same training)."""
    return [r for runs in rep.groups.values() for r in runs]


def _read_inputs(rep: Report) -> dict[Path, object]:
    """The curves and embeddings of the complete runs, by path (a missing file is left out)."""
    out: dict[Path, object] = {}
    for group in rep.groups.values():
        for r in group:
            curves, emb = r.path / "curves.jsonl", r.eval_dir / "embeddings.json"
            if curves.exists():
                out[curves] = read_curves(curves)
            if emb.exists():
                out[emb] = read_embeddings(emb)
    return out


FINAL_COLUMNS = ("stream", "teammate", "held_out", "algo", "seed", "run", "value")


def final_returns(rep: Report, stream: str) -> tuple[list[str], list[str], list[dict]]:
    """The data of the final-return figure of ``stream``: its teammates (stream order), the held-out
    teammates that any complete run of it was evaluated with (``matrix.json`` ``extra``, in the order
    they first appear), and one row per (algorithm, seed, teammate) with the value at the final
    checkpoint: the last column of ``P`` and of ``extra.P`` (NaN where the run has no value)."""
    algos = [a for a in rep.summary.algos if (stream, a) in rep.groups]
    teammates = list(rep.groups[(stream, algos[0])][0].teammates)
    held_out: list[str] = []
    for a in algos:
        for r in rep.groups[(stream, a)]:
            held_out += [t for t in r.extra_teammates if t not in held_out]
    rows = []
    for a in algos:
        for r in rep.groups[(stream, a)]:
            values = [(t, False, float(v)) for t, v in zip(r.teammates, r.P[:, -1])]
            if r.extra_P is not None:
                values += [(t, True, float(v)) for t, v in zip(r.extra_teammates, r.extra_P[:, -1])]
            rows += [{"stream": stream, "teammate": t, "held_out": h, "algo": a, "algorithm": algo_name(a),
                      "seed": r.seed, "run": r.name, "value": v} for t, h, v in values]
    return teammates, held_out, rows


def _final_csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FINAL_COLUMNS)
    for r in rows:
        w.writerow([r["stream"], r["teammate"], str(r["held_out"]).lower(), r["algo"], r["seed"], r["run"],
                    "" if not np.isfinite(r["value"]) else repr(r["value"])])
    return buf.getvalue()


def _write_figures(rep: Report, inputs: dict[Path, object]) -> None:
    from concordctl.report import figures

    fig_dir = rep.out / "figures"
    heat, bars, curves, tsne, final = [], [], [], [], []
    for stream in rep.summary.streams:
        algos = [a for a in rep.summary.algos if (stream, a) in rep.groups]
        slug = _slug(stream)
        metric = rep.groups[(stream, algos[0])][0].metric
        panels = [(algo_name(a), np.mean([r.P for r in rep.groups[(stream, a)]], axis=0),
                   rep.groups[(stream, a)][0].checkpoints, len(rep.groups[(stream, a)])) for a in algos]
        heat.append(figures.p_heatmaps(stream, panels, metric, fig_dir / f"heatmaps_{slug}.png",
                                       rep.groups[(stream, algos[0])][0].teammates))

        square = [(algo_name(a), np.stack([r.max_forgetting for r in rep.groups[(stream, a)]])) for a in algos
                  if all(np.isfinite(r.max_forgetting).all() for r in rep.groups[(stream, a)])]
        bar = square and figures.forgetting_bars(stream, square, metric, fig_dir / f"forgetting_{slug}.png",
                                                 rep.groups[(stream, algos[0])][0].teammates)
        if bar:
            bars.append(bar)
        elif square:
            rep.notes.append(f"{stream}: one teammate, nothing that can be forgotten: no forgetting bar chart.")
        else:
            rep.notes.append(f"{stream}: no square P matrix, no forgetting bar chart.")

        teammates, held_out, rows = final_returns(rep, stream)
        final.append(figures.final_return_bars(stream, rows, teammates, held_out, [algo_name(a) for a in algos],
                                               metric, fig_dir / f"final_{slug}.png"))
        final.append(write_text(fig_dir / f"final_{slug}.csv", _final_csv(rows)))

        curve_panels, no_curves = [], []
        for a in algos:
            have = []
            for r in rep.groups[(stream, a)]:
                path = r.path / "curves.jsonl"
                rows = inputs.get(path, [])
                (have.append((r.seed, rows)) if rows else no_curves.append(r.name))
            if have:
                curve_panels.append((algo_name(a), have))
        if no_curves:
            rep.notes.append(f"{stream}: no training curve (curves.jsonl missing or empty) in "
                             + ", ".join(f"`{n}`" for n in no_curves) + ".")
        if curve_panels:
            curves.append(figures.learning_curves(stream, curve_panels, fig_dir / f"curves_{slug}.png"))

        for a in algos:
            with_emb = [r for r in rep.groups[(stream, a)] if (r.eval_dir / "embeddings.json").exists()]
            if not with_emb:
                continue
            r = with_emb[0]  # one seed: embedding spaces of different seeds are not comparable
            emb = inputs[r.eval_dir / "embeddings.json"]
            why = figures.tsne_skip_reason(len(emb["teammates"]), len(emb["learned"]) + len(emb["predicted"]))
            if why is not None:
                rep.notes.append(f"{r.name}: no t-SNE: {why}.")
                continue
            path = figures.tsne_embeddings(f"{stream}: {algo_name(a)}, seed {r.seed}", emb["teammates"],
                                           emb["learned"], emb["predicted"], emb["predicted_teammate"],
                                           fig_dir / f"tsne_{slug}_{_slug(a)}.png")
            if path is None:
                rep.notes.append(f"{r.name}: too few embeddings for a t-SNE.")
            else:
                tsne.append(path)
    rep.files.update({"heatmaps": heat, "forgetting": bars, "final": final, "curves": curves, "tsne": tsne})


def _rel(rep: Report, path: Path) -> str:
    return path.relative_to(rep.out).as_posix()


def _heldout_markdown(rep: Report, marks: str) -> list[str]:
    lines = ["## Generalisation to held-out teammates", ""]
    h = rep.heldout
    if h is None:
        return lines + ["No held-out teammates were evaluated (pass --extra to concordctl eval matrix).", ""]
    lines += ["Return with teammates from outside the stream (the `extra` rows of `eval/matrix.json`, from "
              "`concordctl eval matrix --extra`) at the final checkpoint, after training on the whole stream "
              "(`P_j(N)`); one row per held-out teammate that a complete run of the stream was evaluated with, and "
              f"the \"{tables.HELDOUT_MEAN}\" row: each seed's mean over them, then mean ± std over seeds. n/a: the "
              "algorithm has no value for that teammate (not evaluated with it). " + marks, ""]
    for st in h.streams:
        if h.mean_teammates[st] != h.teammates[st]:
            covered = ", ".join(f"`{t}`" for t in h.mean_teammates[st]) or "none"
            lines += [f"{st}: the runs were evaluated with different held-out teammates; the mean row covers "
                      f"only those that every run with held-out teammates has ({covered}).", ""]
    without = [st for st in rep.summary.streams if st not in h.streams]
    if without:
        lines += ["Streams without held-out teammates: " + ", ".join(without) + ".", ""]
    lines += [tables.heldout_markdown(h), "Files: [heldout.md](heldout.md), [heldout.tex](heldout.tex), "
              "[heldout.csv](heldout.csv) (with every seed's value).", ""]
    return lines


def _plasticity_markdown(rep: Report, marks: str) -> list[str]:
    p = rep.plasticity
    if p is None:
        return []
    lines = ["## Learning each teammate: P_t(t)", "",
             "`1/N Σ_t P_t(t)`, the diagonal of P: the score with each teammate at the checkpoint right after "
             "its own turn. Not one of the paper's tables, but a learner that does not learn a teammate has "
             "nothing to remember or forget, so read the averages above with it. (A multi-task learner such as "
             "Oracle trains with every teammate at each stage, so its diagonal is not a per-teammate measure.) "
             + marks, "", tables.plasticity_markdown(p)]
    if p.left_out:
        lines += [f"Left out (not one checkpoint per teammate): {', '.join(f'`{n}`' for n in p.left_out)}.", ""]
    return lines + ["Files: [plasticity.md](plasticity.md), [plasticity.csv](plasticity.csv) (every seed's "
                    "own-turn and final value per teammate).", ""]


def _markdown(rep: Report) -> str:
    s = rep.summary
    lines = ["# concordctl report", "",
             f"Runs: {', '.join(f'`{p}`' for p in rep.patterns)}; reference algorithm: {algo_name(rep.reference)}. "
             f"{sum(len(v) for v in rep.groups.values())} complete runs in {len(rep.groups)} groups "
             f"(stream × algorithm), {len(rep.incomplete)} incomplete.", "",
             "## Runs", "", "| run | stream | algorithm | seed | status |", "|---|---|---|---:|---|"]
    for r in sorted(rep.runs, key=lambda r: (r.stream, r.algo, r.seed if r.seed is not None else -1, r.name)):
        status = "complete" if r.complete else f"**incomplete**: {r.reason}"
        lines.append(f"| `{r.name}` | {r.stream} | {algo_name(r.algo)} | {'' if r.seed is None else r.seed} | {status} |")
    lines.append("")
    if rep.incomplete:
        lines += ["## Incomplete runs (excluded from the statistics)", ""]
        lines += [f"- `{r.path}`: {r.reason}" for r in rep.incomplete]
        lines.append("")
    if rep.groups:
        marks = (f"Mean ± std (sample, ddof 1) over seeds, the mean alone for one seed; `+`, `-`, `~`: significantly "
                 f"better than, worse than, not different from {algo_name(rep.reference)} in the same stream "
                 f"(two-sided Wilcoxon rank-sum test, `scipy.stats.ranksums`, level {tables.LEVEL}); the reference "
                 "itself has no mark, and where either side has one seed there is no test (`1 seed: no test`).")
        lines += ["## Table 4 analogue: average coordination performance", "",
                  "Average over teammates of the final checkpoint, `1/N Σ_i P_i(N)`. " + marks, "",
                  tables.table4_markdown(s), "Files: [table4.md](table4.md), [table4.tex](table4.tex), "
                  "[table4.csv](table4.csv) (with every seed's value), [per_seed.csv](per_seed.csv).", "",
                  "## Table 3 analogue: forgetting and forward transfer", "",
                  "Forg. `1/(N-1) Σ_{i<N} (P_i(N) - P_i(i))` (negative = forgot), F. Transfer "
                  "`1/(N-1) Σ_{i≥2} P_i(i-1)`; higher is better for both. " + marks, "",
                  tables.table3_markdown(s), "Files: [table3.md](table3.md), [table3.tex](table3.tex), "
                  "[table3.csv](table3.csv).", ""]
        lines += _plasticity_markdown(rep, marks)
        lines += _heldout_markdown(rep, marks)
        lines += ["## P matrices (the paper's Fig. 12-15)", "",
                  "Row i = teammate, column t = checkpoint after training on task t; mean over seeds.", ""]
        for stream, path in zip(s.streams, rep.files.get("heatmaps", [])):
            first = next(rep.groups[(stream, a)][0] for a in s.algos if (stream, a) in rep.groups)
            score = {"win_rate": "win rate (fraction of test battles won)",
                     "sparse_return": "sparse return (soup rewards per episode)"}.get(first.metric, first.metric)
            lines += [f"### {stream}", "", f"Score: {score}.", "",
                      "Teammates: " + "; ".join(f"{i + 1}. `{t}`" for i, t in enumerate(first.teammates)), "",
                      f"![P matrices, {stream}]({_rel(rep, path)})", ""]
        lines += ["## Forgetting per teammate (the paper's Fig. 4b)", "",
                  "Per teammate, the highest test score from the checkpoint after its task on, minus the final "
                  "one (`max_{t≥i} P_i(t) - P_i(N)`); mean over seeds, error bar: std.", ""]
        lines += [f"![forgetting]({_rel(rep, p)})" for p in rep.files.get("forgetting", [])] + [""]
        lines += ["## Return with each teammate after the whole stream (the paper's Fig. 5a)", "",
                  "Per teammate, the score at the final checkpoint (`P_i(N)`, the last column of each P matrix, "
                  "after training on the whole stream; Oracle's one multi-task checkpoint), one bar per algorithm: "
                  "mean over seeds, error bar: std. Teammates from outside the stream (`eval matrix --extra`, e.g. "
                  "the held-out human proxy of `eval.extra: human`) follow on a grey band, marked held-out. The "
                  "paper draws this for its human partners; it is drawn for every stream. The values, every seed's, "
                  "are in the CSV beside each figure.", ""]
        for p in rep.files.get("final", []):
            lines += [f"![return with each teammate]({_rel(rep, p)})" if p.suffix == ".png" else
                      f"Data: [{p.name}]({_rel(rep, p)}).", ""]
        lines += ["## Learning curves", "", "`train_return` against `total_steps` from `curves.jsonl`, one line per "
                  "seed and task, coloured by task (Oracle: task 0, all teammates).", ""]
        lines += [f"![learning curves]({_rel(rep, p)})" for p in rep.files.get("curves", [])] + [""]
        lines += ["## Teammate embeddings (the paper's Fig. 3)", ""]
        if rep.files.get("tsne"):
            lines += ["t-SNE (scikit-learn, `random_state=0`) of the learned embeddings (stars) and the recogniser's "
                      "per-episode predictions (dots) from `eval/embeddings.json`, coloured by teammate; the lowest "
                      "seed of each algorithm that has them.", ""]
            lines += [f"![t-SNE]({_rel(rep, p)})" for p in rep.files["tsne"]] + [""]
        else:
            few = [n for n in rep.notes if ": no t-SNE: " in n]
            lines += [("Skipped: " + " ".join(few)) if few else "Skipped: no complete run has `eval/embeddings.json`.",
                      ""]
    if rep.files.get("throughput"):
        lines += ["## Training time", "",
                  "From each trained run's `state.json`: env steps, env steps/s over the whole run (learning, "
                  "recognition, periodic evaluation and checkpoints included), wall time and the seconds of each "
                  "part, summed over the run's sessions; the machine where `train` recorded it. Times from "
                  "different machines, or from runs that shared one, are not comparable.", "",
                  tables.throughput_markdown(_trained(rep)),
                  "Files: [throughput.md](throughput.md), [throughput.csv](throughput.csv).", ""]
    if rep.ignored:
        lines += ["## Ignored", "", "Matched by `--runs` but not run folders: "
                  + ", ".join(f"`{p}`" for p in rep.ignored) + ".", ""]
    if rep.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in rep.notes] + [""]
    return "\n".join(lines)
