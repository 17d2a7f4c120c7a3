"""Ranges of the commands' numeric options, in one place.

Each bound keeps a value from reaching code that would allocate without end (a billion envs or
episodes in one batch) or fail deep inside numpy / torch (a negative or 20-digit seed).  They are
passed to ``typer.Option`` as ``**SEED`` and so on; a value outside gives click's usage error
(exit code 2) naming the option and its range.  Floats also refuse ``nan`` and ``inf``
(``callback=finite``), which click's own range check lets through.
"""

from __future__ import annotations

import math

import typer

SEED_MAX = 2**31 - 1

SEED = {"min": 0, "max": SEED_MAX}
THREADS = {"min": 1, "max": 256}
REPEATS = {"min": 1, "max": 100}
# batched envs or games played in one call
ENVS = {"min": 1, "max": 65_536}
# test episodes per teammate and checkpoint, or per pair / member of the zoo
EPISODES = {"min": 1, "max": 1_024}
RECOGNITION_EPISODES = {"min": 1, "max": 64}
RECOGNITION_DRAWS = {"min": 1, "max": 4096}
POPULATION = {"min": 0, "max": 64}          # --mep, --hsp
HSP_CANDIDATES = {"min": 1, "max": 256}
BENCH_STEPS = {"min": 1, "max": 1_000_000}  # env bench's engine and reference steps per run
PPO_UPDATES = {"min": 1, "max": 10_000}
COOK_TIME_CAP = {"min": 1, "max": 1_000}
QUICKSTART_SEEDS = {"min": 1, "max": 100}
JOBS = {"min": 0, "max": 64}


def finite(value: float | None) -> float | None:
    """A typer callback: refuse ``nan`` / ``inf`` with a usage error (exit code 2)."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"{value} is not a finite number")
    return value
