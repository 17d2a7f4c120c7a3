"""Tidy the typer app's help before it is shown.

Typer (in its rich mode) keeps the single line breaks of a docstring's later paragraphs, so text
wrapped at 100 columns in the source comes out as ragged lines; and a command list shows a
command's whole first paragraph.  :func:`tidy` walks every command once: each paragraph of its
help is joined into one line (rich wraps it to the terminal), the command lists get the first
sentence only (``short_help``), and flags lose the ``<bool>`` type label that says nothing.
Paragraphs that hold a list (lines starting with ``-``) keep their lines.
"""

from __future__ import annotations

import inspect
import re

import typer


def reflow(text: str) -> str:
    """Each paragraph of ``text`` (blank-line separated) on one line; list paragraphs kept as they are."""
    paragraphs = inspect.cleandoc(text).split("\n\n")
    out = []
    for para in paragraphs:
        lines = [ln.strip() for ln in para.splitlines() if ln.strip()]
        if any(ln.startswith(("- ", "* ")) for ln in lines):
            out.append("\n".join(lines))
        else:
            out.append(" ".join(lines))
    return "\n\n".join(out)


_SENTENCE = re.compile(r"(?<=[.!?])\s+(?=[A-Z`(])")


def summary(text: str) -> str:
    """The first sentence of the first paragraph (what a command list shows)."""
    first = reflow(text).split("\n\n")[0]
    return _SENTENCE.split(first, maxsplit=1)[0].strip()


def _flags_without_type_label() -> None:
    """A flag's row in the help shows no ``<bool>``: it takes no value (``--help`` and ``--version``
    included, which no command's signature holds)."""
    from typer.core import TyperOption

    original = getattr(TyperOption, "display_type_rich", None)
    if original is None or getattr(original, "_concordctl", False):
        return

    def display_type_rich(self, ctx):
        return None if getattr(self, "is_flag", False) else original(self, ctx)

    display_type_rich._concordctl = True
    TyperOption.display_type_rich = display_type_rich


def _tidy_command(info) -> None:
    callback = info.callback
    text = info.help if isinstance(info.help, str) else inspect.getdoc(callback)
    if text:
        info.help = reflow(text)
        if not isinstance(info.short_help, str):
            info.short_help = summary(text)


def tidy(app: typer.Typer) -> typer.Typer:
    """Apply the above to every command of ``app`` and of its sub-apps (once; returns ``app``)."""
    _flags_without_type_label()
    for info in app.registered_commands:
        _tidy_command(info)
    for group in app.registered_groups:
        sub = group.typer_instance
        if sub is None:
            continue
        help_text = sub.info.help if isinstance(sub.info.help, str) else None
        if help_text and not isinstance(group.short_help, str):
            group.short_help = summary(help_text)
        tidy(sub)
    return app
