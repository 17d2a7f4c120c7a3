"""Helpers shared by the parity tests: random reachable states, action streams, the reference loop."""

from __future__ import annotations

import numpy as np

from concordctl.envs.overcooked import OvercookedVecEnv, get_layout
from concordctl.envs.overcooked import reference as ref

# interact-heavy: interact 40%, each other action 12%
INTERACT_HEAVY = np.array([0.12, 0.12, 0.12, 0.12, 0.12, 0.40])


def canonical(d: dict) -> dict:
    """A state dict with its objects in order of position (the reference keeps insertion order)."""
    out = dict(d)
    out["objects"] = sorted(d["objects"], key=lambda o: tuple(o["position"]))
    out["players"] = [dict(p) for p in d["players"]]
    return out


def _soup(rng, xy, layout, where: str) -> dict:
    """A random soup that play can produce at ``where`` ('pot' or 'loose')."""
    kinds = ["onion", "tomato"] if layout.has_tomatoes else ["onion"]
    if where == "pot":
        n = int(rng.integers(1, 4))
    else:
        n = 3
    ingredients = [kinds[int(rng.integers(len(kinds)))] for _ in range(n)]
    time = layout.recipe_time(tuple(ingredients))
    if n < 3:
        tick = -1
    elif where == "pot":
        tick = int(rng.integers(1, time + 1))
    else:
        tick = time
    idle = tick < 0
    ready = (not idle) and tick >= time
    return {"name": "soup", "position": xy, "_ingredients": [{"name": i, "position": xy} for i in ingredients],
            "cooking_tick": tick, "is_cooking": (not idle) and not ready, "is_ready": ready, "is_idle": idle,
            "cook_time": -1 if idle else time, "_cooking_tick": tick}


def random_state(layout_name: str, rng: np.random.Generator) -> dict:
    """A random state that play can reach: chefs anywhere on the floor, holding anything, objects
    on counters, pots idle with 1-2 ingredients (3 with the wrong mix never stays idle) or cooking."""
    lay = get_layout(layout_name)
    floor = [(x, y) for y, row in enumerate(lay.terrain) for x, c in enumerate(row) if c == " "]
    counters = [(x, y) for y, row in enumerate(lay.terrain) for x, c in enumerate(row) if c == "X"]
    pots = [(x, y) for y, row in enumerate(lay.terrain) for x, c in enumerate(row) if c == "P"]
    items = ["onion", "dish", "soup"] + (["tomato"] if lay.has_tomatoes else [])
    i0, i1 = rng.choice(len(floor), size=2, replace=False)
    players = []
    for i in (i0, i1):
        xy = floor[int(i)]
        ori = [(0, -1), (0, 1), (1, 0), (-1, 0)][int(rng.integers(4))]
        held = None
        if rng.random() < 0.6:
            name = items[int(rng.integers(len(items)))]
            held = _soup(rng, xy, lay, "loose") if name == "soup" else {"name": name, "position": xy}
        players.append({"position": xy, "orientation": ori, "held_object": held})
    objects = []
    for xy in counters:
        if rng.random() < 0.25:
            name = items[int(rng.integers(len(items)))]
            objects.append(_soup(rng, xy, lay, "loose") if name == "soup" else {"name": name, "position": xy})
    for xy in pots:
        if rng.random() < 0.7:
            s = _soup(rng, xy, lay, "pot")
            if s["cooking_tick"] < 0 and len(s["_ingredients"]) == 3:
                continue
            objects.append(s)
    return {"players": players, "objects": objects, "bonus_orders": [],
            "all_orders": [{"ingredients": o} for o in lay.orders], "timestep": int(rng.integers(0, 300))}


def run_parity(layout: str, episodes: int, steps: int, seed: int, random_starts: int, horizon: int = 400,
               env_cls=OvercookedVecEnv) -> dict:
    """Step ``episodes`` games in one engine batch and each through the reference; compare after
    every step.  Returns counts; raises AssertionError with the first difference."""
    rng = np.random.default_rng(seed)
    env = env_cls(layout, num_envs=episodes, horizon=horizon, auto_reset=False, obs="lossless")
    starts = [random_state(layout, rng) if e < random_starts else None for e in range(episodes)]
    if any(s is not None for s in starts):
        base = env.get_state_dicts()
        env.set_state_dicts([s if s is not None else base[e] for e, s in enumerate(starts)])
    mdp = ref.reference_mdp(layout)
    ev_names = ref.event_types()
    from concordctl.envs.overcooked import EVENT_NAMES
    assert list(EVENT_NAMES) == ev_names
    ref_states = [ref.state_from_dict(d) for d in env.get_state_dicts()]
    # the reference adopts the states it was given; check the starts agree before stepping
    for e, s in enumerate(ref_states):
        assert canonical(s.to_dict()) == canonical(env.get_state_dicts()[e]), f"start state {e} differs"
    checked = 0
    rewards = 0.0
    for t in range(steps):
        acts = rng.choice(6, size=(episodes, 2), p=INTERACT_HEAVY)
        obs, reward, done, info = env.step(acts)
        ours = env.get_state_dicts()
        for e in range(episodes):
            new_state, infos = mdp.get_state_transition(ref_states[e], ref.actions(acts[e]))
            ref_states[e] = new_state
            where = f"{layout} env {e} step {t} actions {acts[e].tolist()}"
            assert canonical(new_state.to_dict()) == canonical(ours[e]), f"state differs at {where}"
            assert list(info["sparse_reward_by_agent"][e]) == infos["sparse_reward_by_agent"], f"sparse at {where}"
            assert list(info["shaped_reward_by_agent"][e]) == infos["shaped_reward_by_agent"], f"shaped at {where}"
            for k, name in enumerate(ev_names):
                assert list(info["events"][e, :, k]) == infos["event_infos"][name], f"event {name} at {where}"
            enc = mdp.lossless_state_encoding(new_state, horizon=horizon)
            for view in (0, 1):
                np.testing.assert_array_equal(obs[e, view], enc[view], err_msg=f"encoding view {view} at {where}")
            assert bool(done[e]) == (new_state.timestep >= horizon)
            checked += 1
            rewards += float(reward[e])
    return {"transitions": checked, "sparse_reward": rewards}
