"""Throughput of the engine against the reference package, measured in the same run.

Both do the same kind of work per env step: a joint action drawn uniformly at random, the
transition, and the lossless observation of both chefs, with a reset at the horizon.
"""

from __future__ import annotations

import time

import numpy as np

from concordctl.envs.overcooked.engine import OvercookedVecEnv
from concordctl.envs.overcooked.layouts import get_layout


def bench_engine(layout: str, num_envs: int, steps: int, seed: int = 0, horizon: int = 400,
                 warmup: int = 20) -> float:
    """Env steps per second of the engine (``num_envs * steps`` env steps)."""
    env = OvercookedVecEnv(layout, num_envs=num_envs, horizon=horizon, seed=seed, obs="lossless")
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 6, size=(warmup + steps, num_envs, 2))
    for a in actions[:warmup]:
        env.step(a)
    start = time.perf_counter()
    for a in actions[warmup:]:
        env.step(a)
    return num_envs * steps / (time.perf_counter() - start)


def bench_reference(layout: str, steps: int, seed: int = 0, horizon: int = 400, warmup: int = 20) -> float:
    """Env steps per second of the reference package's mdp on one env (transition + both encodings)."""
    from concordctl.envs.overcooked import reference as ref

    mdp = ref.reference_mdp(get_layout(layout))
    rng = np.random.default_rng(seed)
    actions = [ref.actions(a) for a in rng.integers(0, 6, size=(warmup + steps, 2))]
    state = mdp.get_standard_start_state()

    def run(acts):
        nonlocal state
        for a in acts:
            state, _ = mdp.get_state_transition(state, a)
            mdp.lossless_state_encoding(state, horizon=horizon)
            if state.timestep >= horizon:
                state = mdp.get_standard_start_state()

    run(actions[:warmup])
    start = time.perf_counter()
    run(actions[warmup:])
    return steps / (time.perf_counter() - start)
