"""Throughput of the combat simulator against its plain-Python reference, in the same run.

Combat has no external implementation to compare with (StarCraft II cannot run here), so the
reference is :class:`concordctl.envs.combat.reference.ReferenceCombat`: the same rules for one
battle as a loop over units, ticks and pairs.  Both do the same work per env step: the transition
under a joint action drawn uniformly from each ally's available actions, the allies' observations
and the availability masks, with a reset when a battle ends.  Drawing the actions is not timed.
Each side is timed ``repeats`` times, interleaved, garbage collector off, best run kept (as the
Overcooked bench does).  One env step is one step of the whole team (every ally acts once).
"""

from __future__ import annotations

import random
import time
from typing import Callable

import numpy as np

from concordctl.envs.combat.engine import CombatVecEnv
from concordctl.envs.combat.maps import get_map
from concordctl.envs.combat.reference import ReferenceCombat
from concordctl.envs.overcooked.bench import best_of


def engine_runner(map_name: str, num_envs: int, steps: int, seed: int = 0, warmup: int = 20) -> Callable[[], float]:
    env = CombatVecEnv(map_name, num_envs=num_envs, seed=seed)
    rng = np.random.default_rng(seed)

    def sample() -> np.ndarray:
        av = env._avail
        return np.argmax(rng.random(av.shape) * av, axis=2)

    for _ in range(warmup):
        env.step(sample())

    def run() -> float:
        spent = 0.0
        for _ in range(steps):
            a = sample()
            start = time.perf_counter()
            env.step(a)
            spent += time.perf_counter() - start
        return num_envs * steps / spent

    return run


def reference_runner(map_name: str, steps: int, seed: int = 0, warmup: int = 20) -> Callable[[], float]:
    ref = ReferenceCombat(map_name, seed=seed)
    rng = random.Random(seed)
    avail = ref.avail()

    def play(n: int) -> float:
        nonlocal avail
        spent = 0.0
        for _ in range(n):
            acts = [rng.choice([a for a, ok in enumerate(av) if ok]) for av in avail]
            start = time.perf_counter()
            out = ref.step(acts)
            if out["done"]:
                ref.reset()
            ref.observe()
            avail = ref.avail()
            spent += time.perf_counter() - start
        return n / spent

    play(warmup)
    return lambda: play(steps)


def compare(map_name: str, num_envs: int, steps: int, reference_steps: int, repeats: int = 5, seed: int = 0) -> dict:
    """Best-of-``repeats`` env steps per second of both, and their ratio (the keys of the
    Overcooked bench; ``layout`` holds the map's name)."""
    e_best, r_best = best_of(engine_runner(map_name, num_envs, steps, seed),
                             reference_runner(map_name, reference_steps, seed), repeats)
    return {"layout": get_map(map_name).name, "num_envs": num_envs, "engine_steps_per_s": e_best,
            "reference_steps_per_s": r_best, "ratio": e_best / r_best}
