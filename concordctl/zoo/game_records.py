"""A browser game as a zoo trajectory set, written atomically when the game ends, and its replay.

The arrays follow the imported 2019 trials (``zoo import-human``): ``states`` (the engine's state
dict before each step, as JSON), ``actions [T, 2]`` (int8, the engine's order N S E W STAY
INTERACT), ``rewards [T]`` (the game's sparse reward), ``game [T]`` and ``timestep [T]``. Added:
``time [T]`` (seconds from the game's first tick to each step), ``final_state [1]`` (the state
after the last step, so that the last step replays too) and ``participant [T, 2]`` (each seat's
pseudonymous participant id; empty for an AI seat). The provenance holds the layout, horizon, tick
rate, the seats (who played each), the partner id, the study and game index, the score and whether
the game was played to its end (``complete``). No IP address, name or browser detail is stored.

Each game is its own small zoo file ``<out>/<study>/<game id>.h5`` holding one set
``play/<study>/<layout>/<game id>``: games end at the same time without waiting on each other, and
every file reads with :class:`concordctl.teammates.store.Zoo` (``zoo list --zoo FILE``, ``zoo build
--bc-from``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from concordctl.errors import ConcordError
from concordctl.fileio import write_atomic
from concordctl.teammates.store import TrajectorySet, Zoo, ZooWriter

__all__ = ["build_set", "write_game", "read_sets", "replay_set", "RECORD_KIND"]

RECORD_KIND = "play"


def build_set(*, set_id: str, layout: str, horizon: int, tick_rate: float, states: Sequence[dict],
              final_state: dict, actions: Sequence[Sequence[int]], rewards: Sequence[float],
              times: Sequence[float], seats: list[dict], partner: str, study: str, game_index: int,
              complete: bool, started_utc: str, end_reason: str) -> TrajectorySet:
    T = len(actions)
    participants = [s.get("participant", "") if s["kind"] == "human" else "" for s in seats]
    arrays = {
        "states": np.array([json.dumps(s) for s in states], dtype=object),
        "final_state": np.array([json.dumps(final_state)], dtype=object),
        "actions": np.asarray(actions, dtype=np.int8).reshape(T, 2),
        "rewards": np.asarray(rewards, dtype=np.float32).reshape(T),
        "game": np.full(T, int(game_index), dtype=np.int32),
        "timestep": np.arange(T, dtype=np.int32),
        "time": np.asarray(times, dtype=np.float64).reshape(T),
        "participant": np.array([participants] * T, dtype=object).reshape(T, 2),
    }
    humans = [s["participant"] for s in seats if s["kind"] == "human"]
    prov = {"kind": RECORD_KIND, "source": "concordctl play serve", "layout": layout, "horizon": int(horizon),
            "tick_rate": float(tick_rate), "seats": seats, "partner": partner,
            "participant": humans[0] if len(humans) == 1 else None, "participants": humans,
            "study": study, "game_index": int(game_index), "complete": bool(complete), "end_reason": end_reason,
            "score": float(np.sum(arrays["rewards"])), "transitions": T, "games": 1, "started_utc": started_utc,
            "reward_note": "rewards are the game's (20 per soup)"}
    return TrajectorySet(set_id, arrays, prov)


def write_game(path: Path, ts: TrajectorySet) -> Path:
    """Write one game as its own zoo file, atomically (a temporary file renamed over ``path``)."""
    def write(tmp: Path) -> None:
        with ZooWriter(tmp) as w:
            w.put_trajectories(ts)
    return write_atomic(Path(path), write)


def read_sets(paths: Sequence[Path | str]) -> list[TrajectorySet]:
    """The recorded games in files or folders (folders are searched for ``*.h5``, recursively)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.rglob("*.h5"))
            if not found:
                raise ConcordError(f"{p}: no recorded games (*.h5) in this folder")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise ConcordError(f"{p}: no such file or folder of recorded games")
    out = []
    for f in files:
        with Zoo(f) as z:
            for i in z.trajectory_ids():
                out.append(z.trajectories(i))
    return out


def replay_set(ts: TrajectorySet) -> dict[str, Any]:
    """Replay a recorded game in the engine from its first state with its joint actions.

    Returns ``{"steps", "states_matched", "rewards_matched", "first_mismatch"}``: a state matches
    when the engine's state dict after step t equals (as JSON) the recorded state t+1 (the final
    state after the last step).
    """
    from concordctl.envs.overcooked import OvercookedVecEnv

    states = [json.loads(s) for s in ts.arrays["states"]]
    after = states[1:] + [json.loads(ts.arrays["final_state"][0])]
    actions = np.asarray(ts.arrays["actions"], dtype=np.int64)
    rewards = np.asarray(ts.arrays["rewards"], dtype=np.float64)
    T = actions.shape[0]
    out = {"steps": T, "states_matched": 0, "rewards_matched": 0, "first_mismatch": None}
    if T == 0:
        return out
    horizon = int(ts.provenance.get("horizon", T))
    env = OvercookedVecEnv(ts.provenance["layout"], num_envs=1, horizon=max(horizon, T + 1), obs=None,
                           auto_reset=False)
    env.set_state_dicts([states[0]])
    for t in range(T):
        _, r, _, _ = env.step(actions[t][None])
        got = json.loads(json.dumps(env.get_state_dicts()[0]))
        s_ok, r_ok = got == after[t], float(r[0]) == float(rewards[t])
        out["states_matched"] += s_ok
        out["rewards_matched"] += r_ok
        if out["first_mismatch"] is None and not (s_ok and r_ok):
            out["first_mismatch"] = f"step {t}: " + ("state differs" if not s_ok else
                                                     f"reward {float(r[0]):g}, recorded {rewards[t]:g}")
    return out
