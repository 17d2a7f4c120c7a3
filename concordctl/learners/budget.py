"""Step counts written as ``200000``, ``200_000``, ``200k``, ``1.5M`` or ``2G``: parsed as integers
(the digits and the suffix, never through a float), at most :data:`MAX_STEPS`."""

from __future__ import annotations

import math
import re

MAX_STEPS = 10**9  # env steps per teammate: the paper's budget is 5M, a run of 10^9 would take weeks
_STEPS = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([kKmMgGbB]?)\s*$")
_SUFFIX = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "b": 10**9}
HINT = 'write a whole number of env steps, e.g. 200000, "200k" or "5M"'


def parse_steps(text: str | int | float, maximum: int = MAX_STEPS) -> int:
    """``"5M"`` -> 5_000_000; ``"200k"`` -> 200_000; ``"1.5M"`` -> 1_500_000; a whole float (YAML's
    ``5.0e+6``) is taken as its integer.  Raises ValueError for anything else, a count below 1 or above
    ``maximum``."""
    if isinstance(text, bool):
        raise ValueError(f"not a step count: {text!r} ({HINT})")
    if isinstance(text, float):
        if not math.isfinite(text) or not text.is_integer():
            raise ValueError(f"not a whole number of steps: {text!r}")
        if abs(text) > maximum:  # checked before int(), so no huge integer is ever built
            raise ValueError(f"{text:g} steps is more than the most allowed, {maximum:,}")
        text = int(text)
    if isinstance(text, int):
        value = text
    elif isinstance(text, str):
        s = text.replace("_", "").replace(",", "")
        if len(s) > 40:
            raise ValueError(f"not a step count: {text[:40]!r}... ({HINT})")
        m = _STEPS.fullmatch(s)
        if not m:
            raise ValueError(f"not a step count: {text!r} ({HINT})")
        whole, _, frac = m.group(1).partition(".")
        suffix = _SUFFIX[m.group(2).lower()]
        scaled = int(frac or "0") * suffix
        if scaled % 10 ** len(frac):
            raise ValueError(f"not a whole number of steps: {text!r}")
        value = int(whole or "0") * suffix + scaled // 10 ** len(frac)
    else:
        raise ValueError(f"not a step count: {text!r} ({HINT})")
    if value <= 0:
        raise ValueError(f"must be positive, got {text}")
    if value > maximum:
        raise ValueError(f"{text} is {value:,} steps, more than the most allowed, {maximum:,}")
    return value


def steps_option(text: str, option: str) -> int:
    """A positive step count given on the command line as ``option``; one clear error otherwise."""
    from concordctl.errors import ConcordError

    try:
        return parse_steps(text)
    except ValueError as exc:
        msg = str(exc)
        raise ConcordError(f"{option} {msg}" if msg.startswith("must") else f"{option}: {msg}") from None
