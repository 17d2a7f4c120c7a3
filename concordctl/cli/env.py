"""``concordctl env``: layouts and combat maps, the benchmarks and the 2019 human-data replay."""

from __future__ import annotations

import json
from typing import Optional

import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from concordctl.cli import limits
from concordctl.envs.combat.maps import MAPS as COMBAT_MAPS
from concordctl.envs.combat.maps import is_combat_map
from concordctl.envs.overcooked.layouts import LayoutError, get_layout
from concordctl.zoo.families import FAMILIES

app = typer.Typer(help="Layouts and combat maps, engine benchmarks, the human-data replay.\n\nList and show "
                       "Overcooked layouts and combat maps, benchmark the engines, replay the 2019 human data.",
                  no_args_is_help=True)
console = Console()

TILE_STYLE = {"X": "black on grey70", "O": "bold black on yellow", "T": "bold white on red3",
              "P": "bold white on grey23", "D": "bold black on white", "S": "bold black on green3",
              " ": "on grey11", "1": "bold white on blue", "2": "bold white on dark_orange3"}


@app.command("list")
def list_layouts(json_out: bool = typer.Option(False, "--json", help="Print one JSON array instead of tables."),
                 family: Optional[str] = typer.Option(None, help=f"Only this family: {' or '.join(FAMILIES)}.")):
    """List the layouts and combat maps.

    The built-in Overcooked layouts (name, aliases, size, orders) and combat maps (units,
    AI agents and teammates, episode limit)."""
    from concordctl.errors import ConcordError

    if family is not None and family not in FAMILIES:
        raise ConcordError(f"--family {family!r}: allowed values are {', '.join(FAMILIES)}")
    listings = [f.listing() for name, f in FAMILIES.items() if family in (None, name)]
    if json_out:
        print(json.dumps([r for listing in listings for r in listing.records], indent=2))
        return
    for listing in listings:
        if not listing.rows:
            continue
        table = Table(title=listing.title, caption=listing.caption)
        for col, wraps in listing.columns:
            table.add_column(col, no_wrap=not wraps)
        for row in listing.rows:
            table.add_row(*row)
        console.print(table)


def _unknown(exc: LayoutError) -> LayoutError:
    """An unknown-layout error that also names the combat maps."""
    if str(exc).startswith("unknown layout"):
        return LayoutError(f"{exc}; combat maps: {', '.join(COMBAT_MAPS())}")
    return exc


def _show_combat(name: str) -> None:
    from concordctl.envs.combat.engine import CombatVecEnv
    from concordctl.envs.combat.units import UNIT_TYPES

    m = COMBAT_MAPS()[name]
    env = CombatVecEnv(m, num_envs=1, obs=False)
    console.print(f"[bold]{escape(m.name)}[/] (combat, {m.width:g}x{m.height:g} map, episode limit "
                  f"{m.episode_limit} steps ({m.limit_source}), {m.n_actions} actions, obs {env.obs_dim}, "
                  f"state {env.state_dim})")
    console.print(f"{escape(m.description)}.  In the paper: {escape(m.paper_name)}")
    table = Table(title="Unit types (SMAClite's numbers; ranges edge to edge)", box=box.SIMPLE_HEAD, pad_edge=False,
                  collapse_padding=True)
    for col in ("type", "health", "shield", "armour", "damage", "range", "cd (s)", "speed", "sight", "radius"):
        table.add_column(col, justify="left" if col == "type" else "right")
    for tname in m.unit_types:
        t = UNIT_TYPES[tname]
        dmg = f"{t.damage:g}" + (f"x{t.attacks}" if t.attacks > 1 else "") + (
            f" +{t.bonus_vs_armoured:g}*" if t.bonus_vs_armoured else "")
        table.add_row(t.name, f"{t.health:g}", f"{t.shield:g}", f"{t.armour:g}", dmg, f"{t.range:g}",
                      f"{t.cooldown:g}", f"{t.speed:g}", f"{t.sight:g}", f"{t.radius:g}")
    console.print(table)
    if any(UNIT_TYPES[t].bonus_vs_armoured for t in m.unit_types):
        console.print("[dim]* against armoured targets (stalkers)[/]")
    units = env.unit_dicts(0)
    allies = ", ".join(f"{u['unit']} {u['type']} ({'AI' if u['role'] == 'ai' else 'teammate'})"
                       for u in units if u["team"] == "ally")
    enemies = ", ".join(f"{u['unit']} {u['type']}" for u in units if u["team"] == "enemy")
    console.print(f"[bold]Allies[/]: {allies}")
    console.print(f"[bold]Enemies[/] (scripted): {enemies}")
    console.print("[bold]Start[/] (the rows of the map that hold units, north up; AI units upper case, "
                  "teammates 1.., enemies lower case; m marine, s stalker, z zealot; +-0.5 jitter per episode)")
    style = {"upper": "bold white on blue", "digit": "bold white on dark_orange3", "lower": "bold white on red3"}
    rows = env.render_text(0, cols=int(m.width), rows=int(m.height)).splitlines()
    used = [r for r, row in enumerate(rows) if row.strip(".")]
    for row in rows[max(used[0] - 1, 0):used[-1] + 2]:
        line = Text()
        for ch in row:
            kind = "upper" if ch.isupper() else "digit" if ch.isdigit() else "lower" if ch.isalpha() else None
            line.append(ch, style=style[kind] if kind else "grey50")
        console.print(line)
    console.print(f"Reward: SMAC's (damage + 10 per kill + 200 for the win), scaled so a win returns 20 "
                  f"(max_reward {m.max_reward:g}).  Details: docs/combat.md")


@app.command("show")
def show(layout: str = typer.Argument(..., help="Layout name, alias, path to a layout file, or combat map.")):
    """Draw a layout or a combat map.

    A layout's grid in colour, with its recipes; or a combat map's units and start."""
    if is_combat_map(layout):
        _show_combat(layout)
        return
    try:
        lay = get_layout(layout)
    except LayoutError as exc:
        raise _unknown(exc) from None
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
def bench(layout: str = typer.Option("coordination_ring", help="Layout name, alias or file, or a combat map "
                                                                "(3m, 4m, 2s1z, 2z1s)."),
          num_envs: int = typer.Option(1024, "--num-envs", **limits.ENVS, help="Games stepped together."),
          steps: int = typer.Option(300, **limits.BENCH_STEPS, help="Batched steps of the engine per run."),
          reference_steps: int = typer.Option(2000, "--reference-steps", **limits.BENCH_STEPS,
                                              help="Steps of the reference (one env) per run."),
          repeats: int = typer.Option(5, **limits.REPEATS, help="Runs of each, interleaved; the best of each counts."),
          seed: int = typer.Option(0, **limits.SEED),
          json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Time the engine against its reference.

    Times the engine (random actions, observations of every agent) against a reference on one env
    doing the same work, in the same run, and print the ratio.  Overcooked: the reference package;
    combat maps: the plain-Python reference of the same rules (concordctl.envs.combat.reference)."""
    combat = is_combat_map(layout)
    if combat:
        from concordctl.envs.combat.bench import compare
    else:
        from concordctl.envs.overcooked.bench import compare

        try:
            get_layout(layout)
        except LayoutError as exc:
            raise _unknown(exc) from None

    result = compare(layout, num_envs, steps, reference_steps, repeats, seed)
    if json_out:
        print(json.dumps(result))
        return
    if combat:
        table = Table(title=f"Combat simulator benchmark on {result['layout']} (best of {repeats} runs each)",
                      caption="one env step = one step of the whole team (every ally acts once, the enemy "
                              "replies); random available actions, not timed")
        table.add_column("")
        table.add_column("unit-team steps/s", justify="right")
        table.add_row(f"concordctl combat simulator, {num_envs} envs", f"{result['engine_steps_per_s']:,.0f}")
        table.add_row("reference (plain-Python loop, same rules), 1 env", f"{result['reference_steps_per_s']:,.0f}")
    else:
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
                 cook_time_cap: int = typer.Option(20, **limits.COOK_TIME_CAP, help="Cap of the JavaScript game's cook counter."),
                 json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Replay the 2019 human trials in the engine.

    Puts every recorded state of the 2019 human-human trials into the engine, step the recorded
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
