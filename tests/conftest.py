"""Shared helpers: hand-made Overcooked states in the reference's ``to_dict`` format, and one
step of the reference package (the PyPI ``overcooked``) from such a state."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch

# The policies in these tests are small MLPs: one torch thread is as fast as two, and on a loaded
# 2-core machine several threads contend badly (epochs 100x slower); results do not depend on it.
torch.set_num_threads(1)

# The Ctrl-C tests send SIGINT to commands they start, as a terminal does. A suite started in the
# background of a shell without job control (`.ci/run &`) inherits SIGINT ignored, and so would the
# commands (Python then installs no KeyboardInterrupt handler): give them a terminal's Ctrl-C.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

from concordctl.envs.overcooked import EVENT_NAMES, HSP_EVENT_NAMES, OvercookedVecEnv, get_layout

# orientations as the reference writes them
NORTH, SOUTH, EAST, WEST = (0, -1), (0, 1), (1, 0), (-1, 0)
# learner settings small enough for a run of a few hundred env steps in a test
TINY_LEARNER = {"batch_episodes": 4, "minibatches": 2, "recogniser_train_episodes": 3, "recogniser_val_episodes": 1,
                "recogniser_epochs": 3, "clear_replay_episodes": 4, "ewc_batches": 2, "critic_hidden": 32,
                "buffer_episodes": 16, "threads": 1, "rollout_batches": 1}

# action indices (overcooked-ai's order)
A_N, A_S, A_E, A_W, A_STAY, A_INTERACT = range(6)


def item(name: str, xy: tuple[int, int]) -> dict:
    return {"name": name, "position": tuple(xy)}


def soup(xy: tuple[int, int], ingredients, tick: int = -1, cook_time: int = 20) -> dict:
    """A soup dict as ``SoupState.to_dict()`` writes it (``tick`` -1 = idle)."""
    xy = tuple(xy)
    idle = tick < 0
    ready = (not idle) and tick >= cook_time
    return {"name": "soup", "position": xy, "_ingredients": [item(i, xy) for i in ingredients],
            "cooking_tick": tick, "is_cooking": (not idle) and not ready, "is_ready": ready,
            "is_idle": idle, "cook_time": -1 if idle else cook_time, "_cooking_tick": tick}


def chef(xy, orientation, held: str | dict | None = None) -> dict:
    xy = tuple(xy)
    if isinstance(held, str):
        held = item(held, xy)
    return {"position": xy, "orientation": tuple(orientation), "held_object": held}


def state(layout: str, players, objects=(), timestep: int = 0) -> dict:
    lay = get_layout(layout)
    return {"players": list(players), "objects": list(objects), "bonus_orders": [],
            "all_orders": [{"ingredients": tuple(o)} for o in lay.orders], "timestep": timestep}


def canonical(d: dict) -> dict:
    """A state dict with objects in position order and positions/orientations as tuples."""
    def fix(o):
        if o is None:
            return None
        o = dict(o)
        o["position"] = tuple(o["position"])
        if "_ingredients" in o:
            o["_ingredients"] = [fix(i) for i in o["_ingredients"]]
        return o

    players = [{"position": tuple(p["position"]), "orientation": tuple(p["orientation"]),
                "held_object": fix(p.get("held_object"))} for p in d["players"]]
    objects = sorted((fix(o) for o in d["objects"]), key=lambda o: o["position"])
    return {"players": players, "objects": objects, "timestep": d["timestep"]}


def events_of(info, env_index: int, chef_index: int, kind: str = "events") -> set[str]:
    """Names of the events (``events``) or HSP events (``hsp_events``) that fired for one chef."""
    names = EVENT_NAMES if kind == "events" else HSP_EVENT_NAMES
    return {names[k] for k in np.flatnonzero(info[kind][env_index, chef_index])}


def engine_step(layout: str, states: list[dict], actions, **kwargs):
    """Load ``states`` into a fresh batch, step ``actions`` once; returns (env, obs, reward, done, info)."""
    env = OvercookedVecEnv(layout, num_envs=len(states), auto_reset=False, **kwargs)
    env.set_state_dicts(states)
    obs, reward, done, info = env.step(np.asarray(actions, dtype=np.int64).reshape(len(states), 2))
    return env, obs, reward, done, info


def reference_step(layout: str, state_dict: dict, action_pair, horizon: int = 400):
    """One transition of the reference package: (next state dict, infos, lossless encodings)."""
    from concordctl.envs.overcooked import reference as ref

    mdp = ref.reference_mdp(layout)  # built right before use: the reference's Recipe config is global
    new_state, infos = mdp.get_state_transition(ref.state_from_dict(state_dict), ref.actions(action_pair))
    enc = mdp.lossless_state_encoding(new_state, horizon=horizon)
    return new_state.to_dict(), infos, enc



def fixed_policy(name: str, logits):
    """A zoo record ``cramped_room/<name>/final`` of a policy with fixed action logits (a scripted
    teammate for tiny learner runs)."""
    from concordctl.teammates.policies import CategoricalPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord

    net = CategoricalPolicy(logits=logits)
    return PolicyRecord(id=f"cramped_room/{name}/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance={"kind": "scripted", "layout": "cramped_room",
                                                           "checkpoint": "final"})


@pytest.fixture(scope="session")
def cluster():
    """A real Ray cluster of 2 CPUs, its head in this process (a fresh temp dir and auth token), for
    the tests of `sweep --backend ray` and `zoo build --backend ray`; yields its address for
    ``--address``.  One for the whole session: Ray keeps the first auth token a process reads, so a
    second cluster in the same pytest process would refuse it (InvalidAuthToken)."""
    import secrets
    import shutil
    import tempfile

    ray = pytest.importorskip("ray")
    tmp = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    token = tmp / "token"
    token.write_text(secrets.token_hex(32))
    old = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)  # the commands the tests start connect with it
    ctx = ray.init(num_cpus=2, _temp_dir=str(tmp), include_dashboard=False, log_to_driver=False,
                   logging_level="warning")
    try:
        yield ctx.address_info["gcs_address"]
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old
        shutil.rmtree(tmp, ignore_errors=True)
