"""Errors that the command line reports as one clear message and a non-zero exit."""


class ConcordError(Exception):
    """A user-facing error: bad input, a missing file, an unsupported option."""


class Interrupted(ConcordError):
    """Ctrl-C (SIGINT) stopped a command; the message says what was kept and how to go on.

    The command line prints it as one ``interrupted:`` line and exits 130 (128 + SIGINT)."""

    exit_code = 130
