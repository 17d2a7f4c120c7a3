"""``concordctl play``: Overcooked in the browser with people, zoo policies and trained runs."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

from concordctl.errors import ConcordError

app = typer.Typer(help="Overcooked in the browser with people, zoo policies or runs; recorded.",
                  no_args_is_help=True)
console = Console(stderr=True)
_STUDY = re.compile(r"^[A-Za-z0-9_.+-]+$")


def _partners(layout: str, horizon: int, zoo: Optional[Path], partner_ids: list[str], runs: list[Path]):
    from concordctl.play.agents import load_run_partner, load_zoo_partner
    from concordctl.teammates.store import Zoo

    partners = []
    if partner_ids and zoo is None:
        raise ConcordError("--partner names a zoo policy: give the zoo file with --zoo")
    if zoo is not None:
        ids = list(partner_ids)
        if not ids:  # every final (or single) policy of the layout
            with Zoo(zoo) as z:
                ids = [i for i in z.ids() if z.summary(i)["provenance"].get("layout") == layout
                       and z.summary(i)["provenance"].get("checkpoint") in (None, "final")]
            if not ids:
                raise ConcordError(f"{zoo}: no policy plays {layout!r}; build one with `concordctl zoo build "
                                   f"--layout {layout}` or name a zoo for this layout")
        partners += [load_zoo_partner(zoo, i, layout) for i in ids]
    partners += [load_run_partner(r, layout, horizon) for r in runs]
    return partners


def _check(tick_rate: float, horizon: int, port: int, study: str) -> None:
    if not 0 < tick_rate <= 60:
        raise ConcordError(f"--tick-rate {tick_rate}: allowed values are above 0 and at most 60 steps per second")
    if horizon < 1:
        raise ConcordError(f"--horizon {horizon}: allowed values are positive integers")
    if not 0 <= port <= 65535:
        raise ConcordError(f"--port {port}: allowed values are 0 to 65535")
    if not _STUDY.fullmatch(study):
        raise ConcordError(f"--study {study!r}: use letters, digits and _ . + - only")


@app.command("serve")
def serve(layout: str = typer.Option("cramped_room", "--layout", help="Layout of every game (name, alias or file)."),
          zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file whose policies can be partners."),
          partner: list[str] = typer.Option([], "--partner", help="A zoo policy to offer as a partner (repeatable; "
                                            "default: every final policy of the layout in --zoo)."),
          run: list[Path] = typer.Option([], "--run", help="A run folder (`concordctl train`) whose last "
                                         "checkpoint can be a partner (repeatable)."),
          humans: bool = typer.Option(True, "--humans/--no-humans", help="Offer human + human games (the lobby "
                                      "pairs two browsers)."),
          host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (default: this machine only)."),
          port: int = typer.Option(8000, "--port", help="Port to listen on."),
          tick_rate: float = typer.Option(6.0, "--tick-rate", help="Engine steps per second of every game."),
          horizon: int = typer.Option(400, "--horizon", help="Steps per game."),
          out: Path = typer.Option(Path("play-data"), "--out", help="Folder of the recorded games "
                                   "(<out>/<study>/<game>.h5)."),
          study: str = typer.Option("default", "--study", help="Name the recordings are filed under."),
          seed: int = typer.Option(0, "--seed", help="Seed of the AI partners' sampling (plus the game's number).")):
    """Serve the Overcooked game page for people to play in a browser.

    Open http://HOST:PORT/ in a browser, pick a partner, play with the arrow keys and space.  The server steps the engine at --tick-rate; each game is written to
    <out>/<study>/<game>.h5 (a zoo file with one trajectory set) when it ends, also when a browser
    leaves early (then marked incomplete)."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.play.server import PlayServer, serve as run_server

    _check(tick_rate, horizon, port, study)
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise ConcordError("`play serve` needs the play extra: pip install 'concordctl[play]'") from None
    lay = get_layout(layout)
    partners = _partners(lay.name, horizon, zoo, partner, run)
    if not partners and not humans:
        raise ConcordError("no partner to offer: give --zoo, --partner or --run, or allow --humans")
    server = PlayServer(lay.name, horizon, tick_rate, partners, out, study=study, seed=seed, allow_human=humans)
    console.print(f"serving {escape(lay.name)} at http://{escape(host)}:{port}/ ({tick_rate:g} steps/s, "
                  f"{horizon} steps; partners: {escape(', '.join(server.partners))}); games go to "
                  f"{escape(str(out / study))}/", highlight=False, soft_wrap=True)
    run_server(server, host, port)


@app.command("study")
def study(spec_file: Path = typer.Argument(..., help="The study's YAML file (see docs/play.md)."),
          host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (default: this machine only)."),
          port: int = typer.Option(8000, "--port", help="Port to listen on.")):
    """Run a human study: games with each method's agent, then preferences.

    Each participant who opens http://HOST:PORT/ plays with every method's agent in a Latin-square order, and after each new partner says which of the last two they preferred
    (and rates it, with `rating: true`).  Games, answers and the participants' order go to
    <out>/<name>/ as they happen; stop the server at any time and run the same command again to go on."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.play.agents import Partner, load_run_partner, load_zoo_partner
    from concordctl.play.server import PlayServer, serve as run_server
    from concordctl.play.study import Study, load_study

    spec = load_study(spec_file)
    _check(spec.tick_rate, spec.horizon, port, spec.name)
    lay = get_layout(spec.layout)
    protocol = Study(spec)
    methods = {}
    for p in spec.partners:
        if "run" in p:
            partner = load_run_partner(p["run"], lay.name, spec.horizon, p.get("checkpoint"))
        else:
            partner = load_zoo_partner(p["zoo"], p["id"], lay.name)
        partner.id = f"study:{p['method']}"
        methods[p["method"]] = partner
    server = PlayServer(lay.name, spec.horizon, spec.tick_rate, [Partner("study", "the study's next partner", "study")],
                        spec.out, study=spec.name, seed=spec.seed, allow_human=False, protocol=protocol)
    server.study_partners = methods
    console.print(f"study {escape(spec.name)}: {len(methods)} methods ({escape(', '.join(methods))}), "
                  f"{spec.games_per_partner} game(s) each, {len(protocol.participants)} participant(s) so far; "
                  f"serving http://{escape(host)}:{port}/; everything goes to {escape(str(spec.folder))}/",
                  highlight=False, soft_wrap=True)
    run_server(server, host, port)
