"""``concordctl report``: the paper's tables and figures from evaluated run folders."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from concordctl.errors import ConcordError

app = typer.Typer(help="Tables, figures and report.md from evaluated run folders.")
console = Console()


@app.command("report")
def report(folders: Optional[list[str]] = typer.Argument(None, metavar="RUN",
                                                       help="Run folders (an unquoted glob that the shell expands, "
                                                            "e.g. results/quickstart__*)."),
           runs: list[str] = typer.Option([], "--runs", help="Glob of run folders, quoted (repeatable), e.g. "
                                                              "'results/coord_ring__*'."),
           study: Optional[Path] = typer.Option(None, "--study", help="A study folder (`play study`: <out>/<name>/) "
                                                "instead of runs: Fig. 5(a)/(b) from its games and answers."),
           out: Optional[Path] = typer.Option(None, "--out", help="Folder for report.md, tables, figures (default "
                                              "results/report; with --study, <study>/report)."),
           reference: str = typer.Option("concord", "--reference",
                                         help="Algorithm the Wilcoxon rank-sum marks compare against."),
           json_out: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables.")) -> None:
    """Tables, figures and report.md from evaluated run folders.

    Groups runs by stream and algorithm (seeds within a group) and writes the Table 4 / Table 3 analogues
    (Markdown, LaTeX, CSV, with +/-/~ marks against --reference), P-matrix heatmaps, the forgetting bars,
    learning curves, the t-SNE of Concord's embeddings and report.md.  Incomplete runs are listed and
    left out of the statistics.
    """
    if study is not None:
        return _study_report(study, out or study / "report", json_out)
    out = out or Path("results/report")
    from concordctl.report import build_report

    import glob as globmod

    from concordctl.fileio import ensure_writable_dir

    # folders named one by one are patterns that match only themselves
    patterns = list(runs) + [globmod.escape(f) for f in folders or []]
    if not patterns:
        raise ConcordError("no runs given: name run folders (concordctl report results/quickstart__*), a quoted "
                           "glob (--runs 'results/quickstart__*') or a study folder (--study DIR)")
    ensure_writable_dir(out, "--out")  # before reading and drawing anything
    rep = build_report(patterns, out=out, reference=reference)
    print_report(rep, reference, json_out)


def print_report(rep, reference: str, json_out: bool = False) -> None:
    """What ``report`` says about a built report: its incomplete runs (stderr), then the JSON, or
    its notes, the average-performance table and the path of report.md."""
    from concordctl.report.tables import seeds_phrase, table4_rows

    err = Console(stderr=True)
    for r in rep.incomplete:
        err.print(f"[yellow]warning:[/] {escape(str(r.path))} is incomplete ({escape(r.reason)}); "
                  "left out of the statistics", highlight=False, soft_wrap=True)
    if json_out:
        print(json.dumps(rep.to_json()))
        return
    for note in rep.notes:
        err.print(f"[dim]note:[/] {escape(note)}", highlight=False, soft_wrap=True)
    if rep.groups:
        header, rows = table4_rows(rep.summary)
        phrase = seeds_phrase(c["average"] for c in rep.summary.cells.values())
        table = Table(title=f"Average coordination performance ({phrase}; +/-/~ vs "
                            f"{escape(reference)}, Wilcoxon rank-sum 0.05)")
        for k, h in enumerate(header):
            table.add_column(escape(h), justify="left" if k == 0 else "right")
        for row in rows:
            table.add_row(*(escape(c) for c in row))
        console.print(table)
    console.print(f"wrote {escape(str(rep.report_md))}", highlight=False, soft_wrap=True)


def _study_report(folder: Path, out: Path, json_out: bool) -> None:
    from concordctl.play.report import study_report

    s = study_report(folder, out)
    if json_out:
        print(json.dumps(s))
        return
    table = Table(title=f"Study {escape(s['study'])}: {s['participants']} participants, {s['games']} games, "
                        f"{s['answers']} preference answers")
    for h in ("method", "return with people", "participants", "games", "rating"):
        table.add_column(h, justify="left" if h == "method" else "right")
    for m in s["methods"]:
        r = s["returns"][m]
        ret = "-" if r["mean"] is None else f"{r['mean']:.1f}" + ("" if r["sem"] is None else f" ± {r['sem']:.1f}")
        table.add_row(escape(m), ret, str(r["participants"]), str(r["games"]),
                      "-" if r["rating_mean"] is None else f"{r['rating_mean']:.2f}")
    console.print(table)
    console.print(f"wrote {escape(str(out / 'study.md'))}", highlight=False, soft_wrap=True)
