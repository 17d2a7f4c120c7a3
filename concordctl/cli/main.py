"""The ``concordctl`` command: one typer sub-app per verb group."""

from __future__ import annotations

import sys

import typer
from rich.console import Console
from rich.markup import escape

from concordctl import __version__
from concordctl.cli import env as env_cli
from concordctl.cli import eval as eval_cli
from concordctl.cli import play as play_cli
from concordctl.cli import quickstart as quickstart_cli
from concordctl.cli import report as report_cli
from concordctl.cli import train as train_cli
from concordctl.cli import zoo as zoo_cli
from concordctl.errors import ConcordError

app = typer.Typer(
    name="concordctl",
    help="Continual human-AI coordination research: Overcooked engine, teammate zoo, Concord and baselines.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.add_typer(env_cli.app, name="env")
app.add_typer(zoo_cli.app, name="zoo")
app.add_typer(eval_cli.app, name="eval")
app.add_typer(play_cli.app, name="play")
app.command("quickstart")(quickstart_cli.quickstart)
app.command("train")(train_cli.train)
app.command("report")(report_cli.report)


def _version(value: bool) -> None:
    if value:
        print(f"concordctl {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """concordctl: build teammates, train continual agents, evaluate and report."""


def main() -> None:
    """Entry point: user-facing errors become one red line on stderr and exit code 2."""
    try:
        app(standalone_mode=False)
    except ConcordError as exc:
        Console(stderr=True).print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        Console(stderr=True).print("[red]aborted[/]")
        sys.exit(130)
    except Exception as exc:  # usage errors: click's, or the copy of click that typer vendors
        if isinstance(exc, _click_exceptions()):
            exc.show()
            sys.exit(exc.exit_code)
        raise


def _click_exceptions() -> tuple[type, ...]:
    kinds = []
    try:
        import click

        kinds.append(click.exceptions.ClickException)
    except ImportError:  # pragma: no cover
        pass
    try:
        from typer._click import exceptions as vendored  # typer >= 0.26 vendors click

        kinds.append(vendored.ClickException)
    except ImportError:
        pass
    return tuple(kinds)


if __name__ == "__main__":  # pragma: no cover
    main()
