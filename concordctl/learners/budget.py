"""Step counts written as ``200000``, ``200k``, ``1.5M``."""

from __future__ import annotations

import re

_STEPS = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kKmM]?)\s*$")

# the most env steps any one budget may ask for (ten billion: far beyond the paper's 5M a teammate)
MAX_STEPS = 10_000_000_000


def parse_steps(text: str | int) -> int:
    """``"5M"`` -> 5_000_000; ``"200k"`` -> 200_000; raises ValueError on anything else."""
    if isinstance(text, int) and not isinstance(text, bool):
        return text
    m = _STEPS.match(str(text))
    if not m:
        raise ValueError(f"not a step count: {text!r} (write e.g. 200000, 200k or 1.5M)")
    value = float(m.group(1)) * {"": 1, "k": 1e3, "m": 1e6}[m.group(2).lower()]
    if not value.is_integer():
        raise ValueError(f"not a whole number of steps: {text!r}")
    return int(value)


def steps_option(text: str, option: str) -> int:
    """A positive step count given on the command line as ``option``; one clear error otherwise."""
    from concordctl.errors import ConcordError

    try:
        n = parse_steps(text)
    except ValueError as exc:
        raise ConcordError(f"{option}: {exc}") from None
    if n <= 0:
        raise ConcordError(f"{option} must be positive, got {text}")
    if n > MAX_STEPS:
        raise ConcordError(f"{option} {text}: at most {MAX_STEPS:,} env steps")
    return n
