"""The ``concordctl`` command: one typer sub-app per verb group."""

from __future__ import annotations

import sys

import typer
from rich.console import Console
from rich.markup import escape

from concordctl import __version__
from concordctl.cli import env as env_cli
from concordctl.cli import eval as eval_cli
from concordctl.cli import helptext
from concordctl.cli import play as play_cli
from concordctl.cli import quickstart as quickstart_cli
from concordctl.cli import report as report_cli
from concordctl.cli import sweep as sweep_cli
from concordctl.cli import train as train_cli
from concordctl.cli import zoo as zoo_cli
from concordctl.errors import ConcordError, Interrupted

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
app.command("sweep")(sweep_cli.sweep)
helptext.tidy(app)  # one-line paragraphs and summaries, no `<bool>` (see helptext)


def _version(value: bool) -> None:
    if value:
        print(f"concordctl {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """concordctl: build teammates, train continual agents, evaluate and report."""


def main() -> None:
    """Entry point: user-facing errors and usage errors become one red ``error:`` line on stderr
    and exit code 2; Ctrl-C one ``interrupted:`` line and exit code 130; every other exit code a
    command gives (``typer.Exit(1)``) reaches the shell."""
    err = Console(stderr=True)
    try:
        # standalone_mode=False: typer returns the code of a typer.Exit (and 130 for a Ctrl-C it
        # caught) instead of exiting, so it is passed on here
        code = app(standalone_mode=False, prog_name="concordctl")
    except Interrupted as exc:
        err.print(f"[bold red]interrupted:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except ConcordError as exc:
        err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        code = 130
    except Exception as exc:  # usage errors: click's, or the copy of click that typer vendors
        if not isinstance(exc, _click_exceptions()):
            raise
        if type(exc).__name__ == "NoArgsIsHelpError":  # a group called bare: its help
            exc.show()
            sys.exit(exc.exit_code)
        err.print(f"[bold red]error:[/] {escape(usage_message(exc))}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    if isinstance(code, int) and code != 0:
        if code == 130:
            err.print(f"[bold red]interrupted:[/] {escape(_interrupted_hint(sys.argv[1:]))}", highlight=False,
                      soft_wrap=True)
        sys.exit(code)


def usage_message(exc: Exception, args: list[str] | None = None) -> str:
    """Click's usage error as one line: ``--num-envs 0: input should be greater than or equal to 1
    (see concordctl env bench --help)``."""
    param = getattr(exc, "param", None)
    hint = getattr(exc, "param_hint", None)
    message = getattr(exc, "message", None) or str(exc)
    if type(exc).__name__ == "BadParameter" and (param is not None or hint is not None):
        name = (hint if isinstance(hint, str) else " / ".join(hint) if hint else param.get_error_hint()).replace("'", "")
        value = _given(name, sys.argv[1:] if args is None else args)
        text = f"{name}{'' if value is None else ' ' + value}: {message[:1].lower() + message[1:]}".rstrip(".")
    else:
        text = exc.format_message().rstrip(".")
    ctx = getattr(exc, "ctx", None)
    if ctx is not None:
        text += f" (see {ctx.command_path} --help)"
    return text


def _given(option: str, args: list[str]) -> str | None:
    """The value given to ``option`` (``--num-envs 0`` or ``--num-envs=0``) on the command line."""
    names = option.split(" / ")
    for i, a in enumerate(args):
        if a in names and i + 1 < len(args):
            return args[i + 1]
        for n in names:
            if a.startswith(n + "="):
                return a[len(n) + 1:]
    return None


def _interrupted_hint(args: list[str]) -> str:
    """What an interrupted command leaves behind (train says it itself, with its --resume command)."""
    words = [a for a in args if not a.startswith("-")][:2]
    if words[:1] not in (["env"], ["zoo"], ["eval"]):
        words = words[:1]  # a command of its own: the next word is an option's value
    if words[:1] == ["env"] or words[:2] == ["zoo", "bench"] or words[:2] in (["zoo", "list"], ["zoo", "show"]):
        return f"concordctl {' '.join(words)} stopped; it writes no file, so nothing was lost"
    if words[:2] == ["zoo", "build"]:
        return ("concordctl zoo build stopped; the stages it finished are in the zoo, and a rerun of the same "
                "command continues from there")
    return (f"concordctl {' '.join(words)} stopped; every file is written whole (a temporary file, then a rename), "
            "so nothing is half-written: rerun the same command to finish")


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
