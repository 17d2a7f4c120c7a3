"""Throughput of the engine against the reference package, measured in the same run.

Both do the same kind of work per env step: a joint action drawn uniformly at random, the
transition, and the lossless observation of both chefs, with a reset at the horizon.  Each side
is timed ``repeats`` times, interleaved (engine, reference, engine, ...), and the best run of
each is kept; as in ``timeit``, the garbage collector is off while a run is timed, and the best
run is the one least disturbed by the rest of the machine.
"""

from __future__ import annotations

import gc
import time
from typing import Callable

import numpy as np

from concordctl.envs.overcooked.engine import OvercookedVecEnv
from concordctl.envs.overcooked.layouts import get_layout


def engine_runner(layout: str, num_envs: int, steps: int, seed: int = 0, horizon: int = 400,
                  warmup: int = 50) -> Callable[[], float]:
    """A function that times ``steps`` batched steps and returns env steps per second."""
    env = OvercookedVecEnv(layout, num_envs=num_envs, horizon=horizon, seed=seed, obs="lossless")
    rng = np.random.default_rng(seed)
    for a in rng.integers(0, 6, size=(warmup, num_envs, 2)):
        env.step(a)

    def run() -> float:
        actions = rng.integers(0, 6, size=(steps, num_envs, 2))
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        return num_envs * steps / (time.perf_counter() - start)

    return run


def reference_runner(layout: str, steps: int, seed: int = 0, horizon: int = 400,
                     warmup: int = 50) -> Callable[[], float]:
    """The same for the reference package's mdp on one env (transition + both chefs' encodings)."""
    from concordctl.envs.overcooked import reference as ref

    mdp = ref.reference_mdp(get_layout(layout))
    rng = np.random.default_rng(seed)
    state = mdp.get_standard_start_state()

    def play(n: int) -> float:
        nonlocal state
        actions = [ref.actions(a) for a in rng.integers(0, 6, size=(n, 2))]
        start = time.perf_counter()
        for a in actions:
            state, _ = mdp.get_state_transition(state, a)
            mdp.lossless_state_encoding(state, horizon=horizon)
            if state.timestep >= horizon:
                state = mdp.get_standard_start_state()
        return n / (time.perf_counter() - start)

    play(warmup)
    return lambda: play(steps)


def _without_gc(run: Callable[[], float]) -> float:
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        return run()
    finally:
        if enabled:
            gc.enable()


def best_of(engine: Callable[[], float], reference: Callable[[], float], repeats: int) -> tuple[float, float]:
    """The best rate of each runner over ``repeats`` interleaved runs, each with the garbage collector off."""
    e_best = r_best = 0.0
    for _ in range(repeats):
        e_best = max(e_best, _without_gc(engine))
        r_best = max(r_best, _without_gc(reference))
    return e_best, r_best


def compare(layout: str, num_envs: int, steps: int, reference_steps: int, repeats: int = 5,
            seed: int = 0) -> dict:
    """Best-of-``repeats`` env steps per second of both, and their ratio."""
    e_best, r_best = best_of(engine_runner(layout, num_envs, steps, seed), reference_runner(layout, reference_steps, seed),
                             repeats)
    return {"layout": get_layout(layout).name, "num_envs": num_envs, "engine_steps_per_s": e_best,
            "reference_steps_per_s": r_best, "ratio": e_best / r_best}
