"""``concordctl report``: the paper's tables and figures from evaluated run folders."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

app = typer.Typer(help="Tables, figures and report.md from evaluated run folders.")
console = Console()


@app.command("report")
def report(folders: Optional[list[str]] = typer.Argument(None, metavar="RUN",
                                                       help="Run folders (an unquoted glob that the shell expands, "
                                                            "e.g. results/quickstart__*)."),
           runs: list[str] = typer.Option([], "--runs", help="Glob of run folders, quoted (repeatable), e.g. "
                                                              "'results/coord_ring__*'."),
           out: Path = typer.Option(Path("results/report"), "--out", help="Folder for report.md, tables, figures."),
           reference: str = typer.Option("concord", "--reference",
                                         help="Algorithm the Wilcoxon rank-sum marks compare against."),
           json_out: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables.")) -> None:
    """Tables, figures and report.md from evaluated run folders.

    Groups runs by stream and algorithm (seeds within a group) and writes the Table 4 / Table 3 analogues
    (Markdown, LaTeX, CSV, with +/-/~ marks against --reference), P-matrix heatmaps, the forgetting bars,
    learning curves, the t-SNE of Concord's embeddings and report.md.  Incomplete runs are listed and
    left out of the statistics.
    """
    from concordctl.report import build_report
    from concordctl.report.tables import seeds_phrase, table4_rows

    import glob as globmod

    from concordctl.errors import ConcordError
    from concordctl.fileio import ensure_writable_dir

    # folders named one by one are patterns that match only themselves
    patterns = list(runs) + [globmod.escape(f) for f in folders or []]
    if not patterns:
        raise ConcordError("no runs given: name run folders (concordctl report results/quickstart__*) or a quoted "
                           "glob (--runs 'results/quickstart__*')")
    ensure_writable_dir(out, "--out")  # before reading and drawing anything
    rep = build_report(patterns, out=out, reference=reference)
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
