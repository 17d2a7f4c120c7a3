"""Errors that the command line reports as one clear message and a non-zero exit."""


class ConcordError(Exception):
    """A user-facing error: bad input, a missing file, an unsupported option."""
