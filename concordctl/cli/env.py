"""``concordctl env``: layouts, the engine benchmark and the 2019 human-data replay."""

from __future__ import annotations

import json
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from concordctl.envs.overcooked.layouts import LAYOUTS, get_layout

app = typer.Typer(help="Environments: list and show layouts, benchmark the engine, replay the 2019 human data.",
                  no_args_is_help=True)
console = Console()

TILE_STYLE = {"X": "black on grey70", "O": "bold black on yellow", "T": "bold white on red3",
              "P": "bold white on grey23", "D": "bold black on white", "S": "bold black on green3",
              " ": "on grey11", "1": "bold white on blue", "2": "bold white on dark_orange3"}


def _orders_text(lay) -> str:
    parts = []
    for o in lay.orders:
        counts = "+".join(f"{o.count(i)}{i[0]}" for i in ("onion", "tomato") if o.count(i))
        parts.append(f"{counts} {lay.delivery_value(o)}/{lay.recipe_time(o)}")
    return "\n".join(parts)


@app.command("list")
def list_layouts(json_out: bool = typer.Option(False, "--json", help="Print one JSON array instead of a table.")):
    """List the built-in layouts: name, aliases, size and orders."""
    lays = list(LAYOUTS().values())
    if json_out:
        print(json.dumps([{"name": lay.name, "aliases": list(lay.aliases), "width": lay.width,
                           "height": lay.height, "dynamics": lay.dynamics, "paper_name": lay.paper_name,
                           "orders": [list(o) for o in lay.orders]} for lay in lays], indent=2))
        return
    table = Table(title="Overcooked layouts", caption="orders: ingredients (o onion, t tomato) points/cook ticks")
    for col in ("name", "aliases", "size", "orders", "in the paper"):
        table.add_column(col, no_wrap=col != "in the paper")
    for lay in lays:
        table.add_row(lay.name, ", ".join(lay.aliases), f"{lay.width}x{lay.height}", _orders_text(lay),
                      lay.paper_name or "")
    console.print(table)


@app.command("show")
def show(layout: str = typer.Argument(..., help="Layout name, alias, or path to a layout file.")):
    """Draw a layout's grid in colour, with its recipes."""
    lay = get_layout(layout)
    console.print(f"[bold]{escape(lay.name)}[/] ({lay.width}x{lay.height}, {lay.dynamics} dynamics"
                  + (f", aliases: {escape(', '.join(lay.aliases))}" if lay.aliases else "") + ")")
    for row in lay.grid:
        line = Text()
        for ch in row:
            line.append(f" {ch} ", style=TILE_STYLE[ch])
        console.print(line)
    console.print("[dim]X counter  O onion  T tomato  P pot  D dishes  S serve  1/2 chefs' start[/]")
    console.print("[bold]Recipes[/] (o onion, t tomato)")
    for o in lay.orders:
        what = ", ".join(f"{o.count(i)} {i}" for i in ("onion", "tomato") if o.count(i))
        bonus = " (bonus order)" if o in lay.bonus_orders else ""
        console.print(f"  {what}: {lay.delivery_value(o)} points, cooks in {lay.recipe_time(o)} ticks{bonus}")


@app.command("bench")
def bench(layout: str = typer.Option("coordination_ring", help="Layout name, alias or file."),
          num_envs: int = typer.Option(1024, "--num-envs", min=1, help="Games stepped together."),
          steps: int = typer.Option(300, min=1, help="Batched steps of the engine per run."),
          reference_steps: int = typer.Option(2000, "--reference-steps", min=1,
                                              help="Steps of the reference package (one env) per run."),
          repeats: int = typer.Option(5, min=1, help="Runs of each, interleaved; the best of each counts."),
          seed: int = typer.Option(0),
          json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Time the engine (random actions, lossless observations of both chefs) against the reference
    package on one env doing the same work, in the same run, and print the ratio."""
    from concordctl.envs.overcooked.bench import compare

    result = compare(layout, num_envs, steps, reference_steps, repeats, seed)
    if json_out:
        print(json.dumps(result))
        return
    table = Table(title=f"Engine benchmark on {result['layout']} (best of {repeats} runs each)")
    table.add_column("")
    table.add_column("env steps/s", justify="right")
    table.add_row(f"concordctl engine, {num_envs} envs", f"{result['engine_steps_per_s']:,.0f}")
    table.add_row("reference (overcooked package), 1 env", f"{result['reference_steps_per_s']:,.0f}")
    table.add_row("[bold]ratio[/]", f"[bold]{result['ratio']:,.1f}x[/]")
    console.print(table)


@app.command("replay-human")
def replay_human(layout: Optional[str] = typer.Option(None, help="One of the five layouts of the 2019 data; default all."),
                 split: str = typer.Option("test", help="train, test or both."),
                 cook_time_cap: int = typer.Option(20, help="Cap of the JavaScript game's cook counter."),
                 json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Put every recorded state of the 2019 human-human trials into the engine, step the recorded
    joint action, and count the recorded next states and rewards (x4) it reproduces."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from concordctl.envs.overcooked import OvercookedVecEnv
    from concordctl.envs.overcooked import human_data as hd
    from concordctl.errors import ConcordError

    if split not in ("train", "test", "both"):
        raise ConcordError(f"--split {split!r}: allowed values are train, test, both")
    layouts = None if layout is None else [get_layout(layout).name]
    splits = ["train", "test"] if split == "both" else [split]
    results = {}

    def make_env(lay, num_envs, horizon):
        return OvercookedVecEnv(lay, num_envs=num_envs, horizon=horizon, obs=None)

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=True) as progress:
        for sp in splits:
            task = progress.add_task(f"{sp} split: reading and parsing the trials", total=None)
            games = hd.load_games(sp, layouts=layouts, cook_time_cap=cook_time_cap)
            progress.update(task, description=f"{sp} split: replaying {sum(len(g) for g in games):,} transitions")
            results[sp] = hd.replay(games, make_env)
            progress.remove_task(task)
    ok = all(r["states_matched"] == r["transitions"] == r["rewards_matched"]
             for res in results.values() for r in res.values())
    if json_out:
        print(json.dumps(results, indent=2, default=str))
    else:
        for sp, res in results.items():
            table = Table(title=f"2019 human data, {sp} split: recorded transitions replayed in the engine")
            for col in ("layout", "transitions", "next states reproduced", "rewards matched (x4)"):
                table.add_column(col, justify="right" if col != "layout" else "left")
            for name, r in res.items():
                n = r["transitions"]
                table.add_row(name, f"{n:,}", f"{r['states_matched']:,} ({100 * r['states_matched'] / max(n, 1):.2f}%)",
                              f"{r['rewards_matched']:,} ({100 * r['rewards_matched'] / max(n, 1):.2f}%)")
            console.print(table)
            for name, r in res.items():
                if r.get("first_mismatch"):
                    console.print(f"[yellow]{name}: first mismatch: {escape(str(r['first_mismatch']))}[/]")
    if not ok:
        raise typer.Exit(1)
