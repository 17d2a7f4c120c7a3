"""The batched engine through its public API only.

Expectations come from the rules (FACTS 1.1, the reference's ``resolve_interacts``): hand-made
states are loaded with ``set_state_dicts``, one joint action is stepped, and the outcome derived
by hand is asserted; where convenient the same transition is also run through the reference
package and compared state for state, reward for reward, event for event.

Determinism is part of the contract: the same seed and the same actions give the same run.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (
    A_E, A_INTERACT, A_N, A_S, A_STAY, A_W, EAST, NORTH, SOUTH, WEST,
    canonical, chef, engine_step, events_of, item, reference_step, soup, state,
)

from concordctl.envs.overcooked import (
    EVENT_NAMES, HSP_EVENT_NAMES, LOSSLESS20_CHANNELS, LOSSLESS_CHANNELS, OvercookedVecEnv, get_layout, layout_names,
)
from concordctl.errors import ConcordError

ALL_LAYOUTS = sorted(layout_names())
TOMATO_LAYOUTS = {"many_orders", "open_asymmetric_advantages"}
ONION3 = ["onion"] * 3
C20 = {name: i for i, name in enumerate(LOSSLESS20_CHANNELS)}
C26 = {name: i for i, name in enumerate(LOSSLESS_CHANNELS)}


def tile_mask(layout: str, tiles: str) -> np.ndarray:
    """[W, H] mask of the grid tiles in ``tiles``, read from the layout's rows."""
    lay = get_layout(layout)
    m = np.zeros((lay.width, lay.height), dtype=np.int64)
    for y, row in enumerate(lay.terrain):
        for x, c in enumerate(row):
            m[x, y] = c in tiles
    return m


def assert_matches_reference(layout, st, actions, env, obs, reward, info, b=0, horizon=400):
    """Our transition of env ``b`` equals the reference's from the same state and actions."""
    ref_state, ref_info, ref_enc = reference_step(layout, st, actions, horizon=horizon)
    assert canonical(env.get_state_dicts()[b]) == canonical(ref_state)
    assert list(info["sparse_reward_by_agent"][b]) == ref_info["sparse_reward_by_agent"]
    assert list(info["shaped_reward_by_agent"][b]) == ref_info["shaped_reward_by_agent"]
    assert float(reward[b]) == sum(ref_info["sparse_reward_by_agent"])
    for k, name in enumerate(EVENT_NAMES):
        assert list(info["events"][b, :, k]) == ref_info["event_infos"][name], name
    for view in (0, 1):
        np.testing.assert_array_equal(obs[b, view], ref_enc[view])


# ------------------------------------------------------------------------------------------------
# constants, shapes, static channels
# ------------------------------------------------------------------------------------------------
def test_channel_and_event_constants():
    assert len(LOSSLESS_CHANNELS) == 26 and len(set(LOSSLESS_CHANNELS)) == 26
    assert len(LOSSLESS20_CHANNELS) == 20 and len(set(LOSSLESS20_CHANNELS)) == 20
    assert LOSSLESS20_CHANNELS[:10] == LOSSLESS_CHANNELS[:10]
    for name in ("onions_in_pot", "onions_cook_time", "onion_soup_loc", "dishes", "onions"):
        assert name in LOSSLESS20_CHANNELS
    assert len(EVENT_NAMES) == 25 and len(set(EVENT_NAMES)) == 25
    # the 13 old-format HSP events of FACTS 2 (the last one spelt STAY) are all present
    for name in ("put_onion_on_X", "put_dish_on_X", "put_soup_on_X", "pickup_onion_from_X", "pickup_onion_from_O",
                 "pickup_dish_from_X", "pickup_dish_from_D", "pickup_soup_from_X", "USEFUL_DISH_PICKUP",
                 "SOUP_PICKUP", "PLACEMENT_IN_POT", "delivery", "STAY", "MOVEMENT"):
        assert name in HSP_EVENT_NAMES


@pytest.mark.parametrize("layout", ALL_LAYOUTS)
def test_observation_shapes_and_static_channels(layout):
    lay = get_layout(layout)
    W, H = lay.width, lay.height
    env = OvercookedVecEnv(layout, num_envs=3)
    obs = env.reset()
    assert obs.shape == (3, 2, W, H, 26)
    assert obs.dtype == np.uint8
    assert env.encode("lossless").shape == (3, 2, W, H, 26)
    static = {"pot_loc": "P", "counter_loc": "X", "onion_disp_loc": "O", "tomato_disp_loc": "T",
              "dish_disp_loc": "D", "serve_loc": "S"}
    (x1, y1), (x2, y2) = lay.start_positions
    for view in (0, 1):
        for ch, tile in static.items():
            expected = np.broadcast_to(tile_mask(layout, tile), (3, W, H))
            np.testing.assert_array_equal(obs[:, view, :, :, C26[ch]], expected)
        me, other = ((x1, y1), (x2, y2)) if view == 0 else ((x2, y2), (x1, y1))
        self_loc = np.zeros((W, H))
        self_loc[me] = 1
        other_loc = np.zeros((W, H))
        other_loc[other] = 1
        np.testing.assert_array_equal(obs[0, view, :, :, C26["player_self_loc"]], self_loc)
        np.testing.assert_array_equal(obs[0, view, :, :, C26["player_other_loc"]], other_loc)
        # both chefs start facing north
        np.testing.assert_array_equal(obs[0, view, :, :, C26["self_orientation_north"]], self_loc)
        np.testing.assert_array_equal(obs[0, view, :, :, C26["other_orientation_north"]], other_loc)
        assert obs[0, view, :, :, C26["self_orientation_south"]].sum() == 0
    # nothing cooks, nothing lies around, no urgency at the start of a 400-step episode
    assert obs[..., 16:].sum() == 0
    if layout in TOMATO_LAYOUTS:
        with pytest.raises(ConcordError, match="tomato"):
            env.encode("lossless20")
        with pytest.raises(ConcordError):
            OvercookedVecEnv(layout, num_envs=1, obs="lossless20")
    else:
        o20 = env.encode("lossless20")
        assert o20.shape == (3, 2, W, H, 20)
        np.testing.assert_array_equal(o20[..., :10], obs[..., :10])
        for ch, tile in (("pot_loc", "P"), ("counter_loc", "X"), ("onion_disp_loc", "O"), ("dish_disp_loc", "D"),
                         ("serve_loc", "S")):
            np.testing.assert_array_equal(o20[:, 0, :, :, C20[ch]], np.broadcast_to(tile_mask(layout, tile), (3, W, H)))
        env20 = OvercookedVecEnv(layout, num_envs=2, obs="lossless20")
        assert env20.reset().shape == (2, 2, W, H, 20)


def test_obs_dtype_and_no_observation():
    env = OvercookedVecEnv("cramped_room", num_envs=2, obs_dtype=np.float32)
    assert env.reset().dtype == np.float32
    quiet = OvercookedVecEnv("cramped_room", num_envs=2, obs=None)
    assert quiet.reset() is None
    obs, reward, done, info = quiet.step(np.full((2, 2), A_STAY))
    assert obs is None and reward.shape == (2,) and done.shape == (2,)


def test_urgency_channel_in_the_last_40_steps():
    env = OvercookedVecEnv("cramped_room", num_envs=1, horizon=45)
    stay = np.full((1, 2), A_STAY)
    for t in range(1, 10):
        obs, *_ = env.step(stay)
        # urgent once fewer than 40 steps are left: from timestep 6 of 45
        assert obs[0, :, :, :, C26["urgency"]].all() == (45 - t < 40)
        assert obs[0, :, :, :, C26["urgency"]].any() == (45 - t < 40)


@pytest.mark.parametrize("bad", [dict(num_envs=0), dict(horizon=0), dict(obs="pixels")])
def test_constructor_rejects_bad_arguments(bad):
    kwargs = dict(num_envs=1) | bad
    with pytest.raises(ConcordError):
        OvercookedVecEnv("cramped_room", **kwargs)


# ------------------------------------------------------------------------------------------------
# determinism, random starts, auto-reset
# ------------------------------------------------------------------------------------------------
def test_same_seed_same_actions_same_run():
    """Deterministic: two engines with the same seed fed the same seeded random actions agree on
    every observation, reward, done flag, info array and state dict for 450 steps (with
    random-start resets at the horizon in between)."""
    a = OvercookedVecEnv("coordination_ring", num_envs=8, horizon=60, seed=7, random_start=True)
    b = OvercookedVecEnv("coordination_ring", num_envs=8, horizon=60, seed=7, random_start=True)
    np.testing.assert_array_equal(a.encode(), b.encode())
    assert a.get_state_dicts() == b.get_state_dicts()
    rng = np.random.default_rng(123)
    p = [0.12, 0.12, 0.12, 0.12, 0.12, 0.40]
    n_events = 0
    for _ in range(450):
        acts = rng.choice(6, size=(8, 2), p=p)
        oa, ra, da, ia = a.step(acts)
        ob, rb, db, ib = b.step(acts.copy())
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        for key in ("sparse_reward_by_agent", "shaped_reward_by_agent", "events", "hsp_events"):
            np.testing.assert_array_equal(ia[key], ib[key])
        assert ("episode" in ia) == ("episode" in ib)
        if "episode" in ia:
            for key, val in ia["episode"].items():
                np.testing.assert_array_equal(val, ib["episode"][key])
        assert a.get_state_dicts() == b.get_state_dicts()
        n_events += int(ia["events"].sum())
    assert n_events > 0  # the run did something worth comparing


def test_different_seed_gives_different_random_starts():
    a = OvercookedVecEnv("counter_circuit", num_envs=16, seed=0, random_start=True)
    b = OvercookedVecEnv("counter_circuit", num_envs=16, seed=1, random_start=True)
    pa = [tuple(p["position"] for p in d["players"]) for d in a.get_state_dicts()]
    pb = [tuple(p["position"] for p in d["players"]) for d in b.get_state_dicts()]
    assert pa != pb
    # random starts are spread out, on floor, the two chefs apart
    terrain = get_layout("counter_circuit").terrain
    assert len(set(pa)) > 1
    for p0, p1 in pa + pb:
        assert p0 != p1
        assert terrain[p0[1]][p0[0]] == " " and terrain[p1[1]][p1[0]] == " "
    # reset(seed) replays the same draw
    a.reset(seed=5)
    first = a.get_state_dicts()
    a.reset(seed=5)
    assert a.get_state_dicts() == first


def test_fixed_start_is_the_layout_start_tiles():
    lay = get_layout("asymmetric_advantages")
    env = OvercookedVecEnv(lay.name, num_envs=4, seed=3)
    for d in env.get_state_dicts():
        assert tuple(tuple(p["position"]) for p in d["players"]) == lay.start_positions
        assert all(tuple(p["orientation"]) == NORTH and p["held_object"] is None for p in d["players"])
        assert d["objects"] == [] and d["timestep"] == 0


def _delivery_start():
    """cramped_room, env 0: chef 1 at (3, 2) facing the serving tile (3, 3) with a ready onion soup."""
    return state("cramped_room", [chef((3, 2), SOUTH, soup((3, 2), ONION3, 20)), chef((1, 1), NORTH)])


def test_auto_reset_at_the_horizon():
    env = OvercookedVecEnv("cramped_room", num_envs=3, horizon=5, seed=0)
    starts = env.get_state_dicts()
    env.set_state_dicts([_delivery_start(), starts[1], starts[2]])
    rng = np.random.default_rng(11)
    acts = rng.integers(0, 6, size=(5, 3, 2))
    acts[0, 0] = (A_INTERACT, A_STAY)  # env 0 delivers on the first step
    sums = np.zeros(3)
    shaped = np.zeros((3, 2))
    events = np.zeros((3, 2, len(EVENT_NAMES)))
    hsp = np.zeros((3, 2, len(HSP_EVENT_NAMES)))
    for t in range(5):
        obs, reward, done, info = env.step(acts[t])
        sums += reward
        shaped += info["shaped_reward_by_agent"]
        events += info["events"]
        hsp += info["hsp_events"]
        if t < 4:
            assert not done.any()
            assert "episode" not in info
    assert done.all()
    ep = info["episode"]
    np.testing.assert_array_equal(ep["env_ids"], [0, 1, 2])
    np.testing.assert_array_equal(ep["sparse_return"], sums)
    assert sums[0] >= 20  # the delivery is in there
    np.testing.assert_array_equal(ep["length"], [5, 5, 5])
    np.testing.assert_array_equal(ep["shaped_return_by_agent"], shaped)
    np.testing.assert_array_equal(ep["event_counts"], events)
    np.testing.assert_array_equal(ep["hsp_event_counts"], hsp)
    np.testing.assert_array_equal(ep["sparse_return_by_agent"].sum(1), sums)
    # the returned observation is the new episode's first, as a fresh engine's reset gives it
    fresh = OvercookedVecEnv("cramped_room", num_envs=3, horizon=5, seed=0)
    np.testing.assert_array_equal(obs, fresh.reset())
    assert env.get_state_dicts() == fresh.get_state_dicts()
    # and the next episode's statistics start from zero
    for _ in range(5):
        obs, reward, done, info = env.step(np.full((3, 2), A_STAY))
    np.testing.assert_array_equal(info["episode"]["sparse_return"], [0, 0, 0])
    np.testing.assert_array_equal(info["episode"]["hsp_event_counts"][:, :, HSP_EVENT_NAMES.index("STAY")], 5)


def test_auto_reset_only_resets_the_finished_envs():
    env = OvercookedVecEnv("cramped_room", num_envs=2, horizon=5)
    d = env.get_state_dicts()
    d[1]["timestep"] = 2  # env 1 is 2 steps into its episode
    env.set_state_dicts(d)
    for t in range(3):
        obs, reward, done, info = env.step(np.array([[A_STAY, A_STAY], [A_N, A_STAY]]))
    np.testing.assert_array_equal(done, [False, True])
    np.testing.assert_array_equal(info["episode"]["env_ids"], [1])
    after = env.get_state_dicts()
    assert after[0]["timestep"] == 3 and after[1]["timestep"] == 0


def test_without_auto_reset_the_state_is_kept():
    env = OvercookedVecEnv("cramped_room", num_envs=1, horizon=5, auto_reset=False)
    env.set_state_dicts([_delivery_start()])
    total = 0.0
    for t in range(5):
        obs, reward, done, info = env.step(np.array([[A_INTERACT if t == 0 else A_STAY, A_STAY]]))
        total += float(reward[0])
    assert done.all()
    assert info["episode"]["sparse_return"][0] == total == 20
    d = env.get_state_dicts()[0]
    assert d["timestep"] == 5
    assert tuple(d["players"][0]["position"]) == (3, 2)  # not back at the start tile (1, 2)
    assert d["players"][0]["held_object"] is None  # the soup was delivered
    np.testing.assert_array_equal(obs, env.encode("lossless"))
    assert not np.array_equal(obs, OvercookedVecEnv("cramped_room", num_envs=1, horizon=5).reset())


# ------------------------------------------------------------------------------------------------
# hand-made scenarios (cramped_room unless said otherwise):
#   y0 XXPXX   pot (2, 0)
#   y1 O  2O   onion dispensers (0, 1), (4, 1)
#   y2 X1  X
#   y3 XDXSX   dish dispenser (1, 3), serving tile (3, 3)
# ------------------------------------------------------------------------------------------------
def test_third_onion_starts_cooking_and_ticks_once():
    st = state("cramped_room", [chef((2, 1), NORTH, "onion"), chef((1, 2), WEST)], [soup((2, 0), ["onion"] * 2)])
    env, obs, reward, done, info = engine_step("cramped_room", [st], [A_INTERACT, A_STAY])
    d = env.get_state_dicts()[0]
    (pot,) = d["objects"]
    assert pot["position"] == (2, 0) and pot["name"] == "soup"
    assert [i["name"] for i in pot["_ingredients"]] == ONION3
    assert pot["cooking_tick"] == 1  # old dynamics: cooking begins by itself, then one tick
    assert pot["is_cooking"] and not pot["is_ready"]
    assert d["players"][0]["held_object"] is None
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[3, 0]])
    assert reward[0] == 0
    assert "potting_onion" in events_of(info, 0, 0)
    assert events_of(info, 0, 1) == set()
    assert events_of(info, 0, 0, "hsp_events") == {"PLACEMENT_IN_POT"}
    # the encoding shows 3 onions in the pot with 19 ticks to go
    assert obs[0, 0, 2, 0, C26["onions_in_soup"]] == 3
    assert obs[0, 0, 2, 0, C26["soup_cook_time_remaining"]] == 19
    assert_matches_reference("cramped_room", st, [A_INTERACT, A_STAY], env, obs, reward, info)


def test_soup_cooks_to_ready_in_its_cook_time():
    st = state("cramped_room", [chef((1, 1), NORTH), chef((3, 2), EAST)], [soup((2, 0), ONION3, 1)])
    env = OvercookedVecEnv("cramped_room", num_envs=1, auto_reset=False)
    env.set_state_dicts([st])
    for t in range(2, 21):
        env.step(np.array([[A_STAY, A_STAY]]))
        (pot,) = env.get_state_dicts()[0]["objects"]
        assert pot["cooking_tick"] == t
        assert pot["is_ready"] == (t == 20)
    env.step(np.array([[A_STAY, A_STAY]]))
    assert env.get_state_dicts()[0]["objects"][0]["cooking_tick"] == 20  # never past the cook time


def test_picking_up_a_ready_soup_with_a_dish():
    st = state("cramped_room", [chef((2, 1), NORTH, "dish"), chef((1, 2), WEST)], [soup((2, 0), ONION3, 20)])
    env, obs, reward, done, info = engine_step("cramped_room", [st], [A_INTERACT, A_STAY])
    d = env.get_state_dicts()[0]
    assert d["objects"] == []
    held = d["players"][0]["held_object"]
    assert held["name"] == "soup" and [i["name"] for i in held["_ingredients"]] == ONION3 and held["is_ready"]
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[5, 0]])
    assert "soup_pickup" in events_of(info, 0, 0)
    assert events_of(info, 0, 0, "hsp_events") == {"SOUP_PICKUP"}
    assert_matches_reference("cramped_room", st, [A_INTERACT, A_STAY], env, obs, reward, info)


def test_a_dish_does_not_take_an_unready_soup():
    st = state("cramped_room", [chef((2, 1), NORTH, "dish"), chef((1, 2), WEST)], [soup((2, 0), ONION3, 7)])
    env, obs, reward, done, info = engine_step("cramped_room", [st], [A_INTERACT, A_STAY])
    d = env.get_state_dicts()[0]
    assert d["players"][0]["held_object"]["name"] == "dish"
    assert d["objects"][0]["cooking_tick"] == 8
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[0, 0]])
    assert "soup_pickup" not in events_of(info, 0, 0)
    assert_matches_reference("cramped_room", st, [A_INTERACT, A_STAY], env, obs, reward, info)


def test_delivering_a_soup():
    st = _delivery_start()
    env, obs, reward, done, info = engine_step("cramped_room", [st], [A_INTERACT, A_STAY])
    assert reward[0] == 20
    np.testing.assert_array_equal(info["sparse_reward_by_agent"], [[20, 0]])
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[0, 0]])
    assert "soup_delivery" in events_of(info, 0, 0)
    assert events_of(info, 0, 0, "hsp_events") == {"delivery"}
    assert env.get_state_dicts()[0]["players"][0]["held_object"] is None
    assert_matches_reference("cramped_room", st, [A_INTERACT, A_STAY], env, obs, reward, info)


@pytest.mark.parametrize("ingredients,tick,value", [
    (["onion", "tomato", "tomato"], 10, 10),   # an order worth 10 (cooks in 10)
    (["tomato"] * 3, 20, 20),                  # an order worth 20
    (["onion", "onion", "tomato"], 20, 0),     # not an order: consumed, worth nothing
])
def test_delivery_values_in_many_orders(ingredients, tick, value):
    # many_orders: serving tile (2, 4), reached from (2, 3) facing south
    st = state("many_orders", [chef((2, 3), SOUTH, soup((2, 3), ingredients, tick, cook_time=tick)),
                               chef((1, 1), NORTH)])
    env, obs, reward, done, info = engine_step("many_orders", [st], [A_INTERACT, A_STAY])
    assert reward[0] == value
    assert env.get_state_dicts()[0]["players"][0]["held_object"] is None
    assert "soup_delivery" in events_of(info, 0, 0)
    assert_matches_reference("many_orders", st, [A_INTERACT, A_STAY], env, obs, reward, info)


@pytest.mark.parametrize("case,p0,p1,actions,expected", [
    # both step into (2, 1): both stay
    ("same_cell", (1, 1), (3, 1), (A_E, A_W), ((1, 1), (3, 1))),
    # one steps onto the other's cell while that one stays: both stay
    ("onto_standing", (1, 1), (2, 1), (A_E, A_STAY), ((1, 1), (2, 1))),
    # they swap cells: both stay
    ("swap", (1, 1), (2, 1), (A_E, A_W), ((1, 1), (2, 1))),
    # control: one follows the other, who moves away; both move
    ("follow", (1, 1), (2, 1), (A_E, A_E), ((2, 1), (3, 1))),
    # control: a move into a counter is blocked, the other moves
    ("wall", (1, 1), (3, 2), (A_N, A_W), ((1, 1), (2, 2))),
])
def test_collisions(case, p0, p1, actions, expected):
    st = state("cramped_room", [chef(p0, SOUTH), chef(p1, SOUTH)])
    env, obs, reward, done, info = engine_step("cramped_room", [st], actions)
    d = env.get_state_dicts()[0]
    assert tuple(tuple(p["position"]) for p in d["players"]) == expected
    # the orientation follows a move action even when the move does not happen
    headings = {A_N: NORTH, A_S: SOUTH, A_E: EAST, A_W: WEST, A_STAY: SOUTH}
    assert tuple(tuple(p["orientation"]) for p in d["players"]) == (headings[actions[0]], headings[actions[1]])
    assert_matches_reference("cramped_room", st, list(actions), env, obs, reward, info)


# (case, chef 1's position / heading / held object, objects, chef 1's action, its expected HSP events)
HSP_CASES = [
    ("onion_from_O", (1, 1), WEST, None, [], A_INTERACT, {"pickup_onion_from_O"}),
    ("onion_from_X", (1, 1), NORTH, None, [item("onion", (1, 0))], A_INTERACT, {"pickup_onion_from_X"}),
    ("dish_from_D", (1, 2), SOUTH, None, [], A_INTERACT, {"pickup_dish_from_D"}),
    ("useful_dish_from_D", (1, 2), SOUTH, None, [soup((2, 0), ONION3, 5)], A_INTERACT,
     {"pickup_dish_from_D", "USEFUL_DISH_PICKUP"}),
    ("dish_from_X", (1, 2), WEST, None, [item("dish", (0, 2))], A_INTERACT, {"pickup_dish_from_X"}),
    ("soup_from_X", (1, 2), WEST, None, [soup((0, 2), ONION3, 20)], A_INTERACT, {"pickup_soup_from_X"}),
    ("onion_on_X", (1, 2), WEST, "onion", [], A_INTERACT, {"put_onion_on_X"}),
    ("dish_on_X", (1, 2), WEST, "dish", [], A_INTERACT, {"put_dish_on_X"}),
    ("soup_on_X", (1, 2), WEST, "soup", [], A_INTERACT, {"put_soup_on_X"}),
    ("potting", (2, 1), NORTH, "onion", [], A_INTERACT, {"PLACEMENT_IN_POT"}),
    ("move", (1, 1), NORTH, None, [], A_S, {"MOVEMENT"}),
    ("stay", (1, 1), NORTH, "onion", [], A_STAY, {"STAY"}),
]


@pytest.mark.parametrize("case,xy,heading,held,objects,action,expected", HSP_CASES, ids=[c[0] for c in HSP_CASES])
def test_hsp_events(case, xy, heading, held, objects, action, expected):
    if held == "soup":
        held = soup(xy, ONION3, 20)
    st = state("cramped_room", [chef(xy, heading, held), chef((3, 2), EAST)], objects)
    env, obs, reward, done, info = engine_step("cramped_room", [st], [action, A_STAY])
    assert events_of(info, 0, 0, "hsp_events") == expected
    assert events_of(info, 0, 1, "hsp_events") == {"STAY"}
    assert_matches_reference("cramped_room", st, [action, A_STAY], env, obs, reward, info)


def test_hsp_tomato_from_dispenser():
    # many_orders: tomato dispenser (4, 2), reached from (3, 2) facing east
    st = state("many_orders", [chef((3, 2), EAST), chef((1, 1), NORTH)])
    env, obs, reward, done, info = engine_step("many_orders", [st], [A_INTERACT, A_STAY])
    assert events_of(info, 0, 0, "hsp_events") == {"pickup_tomato_from_T"}
    assert env.get_state_dicts()[0]["players"][0]["held_object"]["name"] == "tomato"
    assert_matches_reference("many_orders", st, [A_INTERACT, A_STAY], env, obs, reward, info)


def test_hsp_stay_and_movement_counts_over_an_episode():
    # cramped_room from the start tiles: chef 1 at (1, 2), chef 2 at (3, 1); no move below is blocked
    seq0 = [A_N, A_S, A_STAY, A_E, A_INTERACT, A_STAY]  # (1,1) (1,2) . (2,2) faces floor .
    seq1 = [A_STAY, A_W, A_STAY, A_E, A_STAY, A_S]      # . (2,1) . (3,1) . (3,2)
    env = OvercookedVecEnv("cramped_room", num_envs=1, horizon=len(seq0))
    for a0, a1 in zip(seq0, seq1):
        obs, reward, done, info = env.step(np.array([[a0, a1]]))
    counts = info["episode"]["hsp_event_counts"][0]
    stay, move = HSP_EVENT_NAMES.index("STAY"), HSP_EVENT_NAMES.index("MOVEMENT")
    assert counts[0, move] == sum(a < 4 for a in seq0) == 3
    assert counts[0, stay] == seq0.count(A_STAY) == 2
    assert counts[1, move] == sum(a < 4 for a in seq1) == 3
    assert counts[1, stay] == seq1.count(A_STAY) == 3


# coordination_ring: the centre counter (2, 2) is reached from (2, 1) facing south and from (1, 2)
# facing east, so both chefs can work on it in the same step
def test_chef_one_acts_first_on_a_shared_counter():
    lay = "coordination_ring"
    both = [A_INTERACT, A_INTERACT]
    # an onion on the counter, both reach for it: chef 1 gets it, chef 2 nothing
    st1 = state(lay, [chef((2, 1), SOUTH), chef((1, 2), EAST)], [item("onion", (2, 2))])
    # chef 1 puts an onion down and chef 2 picks it up in the same step
    st2 = state(lay, [chef((2, 1), SOUTH, "onion"), chef((1, 2), EAST)])
    # mirrored: chef 2 puts it down, chef 1 (acting first) found the counter empty
    st3 = state(lay, [chef((2, 1), SOUTH), chef((1, 2), EAST, "onion")])
    env, obs, reward, done, info = engine_step(lay, [st1, st2, st3], [both] * 3)
    d1, d2, d3 = env.get_state_dicts()

    def held(d):
        return [p["held_object"] and p["held_object"]["name"] for p in d["players"]]

    assert held(d1) == ["onion", None] and d1["objects"] == []
    assert events_of(info, 0, 0) >= {"onion_pickup"} and events_of(info, 0, 1) == set()
    assert held(d2) == [None, "onion"] and d2["objects"] == []
    assert events_of(info, 1, 0, "hsp_events") == {"put_onion_on_X"}
    assert events_of(info, 1, 1, "hsp_events") == {"pickup_onion_from_X"}
    assert held(d3) == [None, None] and [o["name"] for o in d3["objects"]] == ["onion"]
    assert events_of(info, 2, 1, "hsp_events") == {"put_onion_on_X"}
    assert "pickup_onion_from_X" not in events_of(info, 2, 0, "hsp_events")
    for b, st in enumerate([st1, st2, st3]):
        assert_matches_reference(lay, st, both, env, obs, reward, info, b=b)


def test_chef_one_fills_a_shared_pot_first():
    # asymmetric_advantages: pot (4, 2) is reached from (3, 2) facing east and (5, 2) facing west
    lay = "asymmetric_advantages"
    st = state(lay, [chef((3, 2), EAST, "onion"), chef((5, 2), WEST, "onion")], [soup((4, 2), ["onion"] * 2)])
    env, obs, reward, done, info = engine_step(lay, [st], [A_INTERACT, A_INTERACT])
    d = env.get_state_dicts()[0]
    assert d["players"][0]["held_object"] is None
    assert d["players"][1]["held_object"]["name"] == "onion"  # the pot was full when chef 2 acted
    pot = [o for o in d["objects"] if o["position"] == (4, 2)][0]
    assert len(pot["_ingredients"]) == 3 and pot["cooking_tick"] == 1
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[3, 0]])
    assert_matches_reference(lay, st, [A_INTERACT, A_INTERACT], env, obs, reward, info)


def _shaping_states():
    lay = "cramped_room"
    other = chef((3, 2), EAST)
    return [
        state(lay, [chef((2, 1), NORTH, "onion"), other]),                          # potting
        state(lay, [chef((1, 2), SOUTH), other], [soup((2, 0), ONION3, 5)]),       # useful dish pickup
        state(lay, [chef((2, 1), NORTH, "dish"), other], [soup((2, 0), ONION3, 20)]),  # soup pickup
    ]


def test_shaping_weights():
    acts = [[A_INTERACT, A_STAY]] * 3
    _, _, _, _, default = engine_step("cramped_room", _shaping_states(), acts)
    np.testing.assert_array_equal(default["shaped_reward_by_agent"], [[3, 0], [3, 0], [5, 0]])
    assert "useful_dish_pickup" in events_of(default, 1, 0)
    weights = {"placement_in_pot": 1, "dish_pickup": 0, "soup_pickup": 2}
    _, _, _, _, custom = engine_step("cramped_room", _shaping_states(), acts, shaping=weights)
    np.testing.assert_array_equal(custom["shaped_reward_by_agent"], [[1, 0], [0, 0], [2, 0]])
    np.testing.assert_array_equal(custom["events"], default["events"])  # events do not depend on weights
    # a partial dict keeps the other defaults
    _, _, _, _, partial = engine_step("cramped_room", _shaping_states(), acts, shaping={"soup_pickup": 7})
    np.testing.assert_array_equal(partial["shaped_reward_by_agent"], [[3, 0], [3, 0], [7, 0]])


def test_a_useless_dish_pickup_earns_no_shaping():
    # no soup anywhere: the dish is not useful
    st = state("cramped_room", [chef((1, 2), SOUTH), chef((3, 2), EAST)])
    env, obs, reward, done, info = engine_step("cramped_room", [st], [A_INTERACT, A_STAY])
    np.testing.assert_array_equal(info["shaped_reward_by_agent"], [[0, 0]])
    assert events_of(info, 0, 0) == {"dish_pickup"}
    assert_matches_reference("cramped_room", st, [A_INTERACT, A_STAY], env, obs, reward, info)


def test_unknown_shaping_key():
    with pytest.raises(ConcordError, match="delivery"):
        OvercookedVecEnv("cramped_room", shaping={"delivery": 20})


# ------------------------------------------------------------------------------------------------
# the 20-channel encoding on a hand state (coordination_ring: pots (3, 0) and (4, 1))
# ------------------------------------------------------------------------------------------------
def test_lossless20_soup_channels():
    lay = "coordination_ring"
    # nothing held here lies in the kitchen too (HSP's hiding rule: tests/test_hsp_exact_obs.py)
    st_a = state(lay, [chef((1, 1), NORTH), chef((3, 3), SOUTH, "onion")],
                 [soup((3, 0), ["onion"] * 2), soup((4, 1), ONION3, 7), soup((2, 2), ONION3, 20),
                  item("dish", (4, 2))])
    st_b = state(lay, [chef((1, 1), NORTH, "dish"), chef((3, 3), SOUTH)], [soup((3, 0), ONION3, 20)])
    env = OvercookedVecEnv(lay, num_envs=2, obs="lossless20")
    obs = env.set_state_dicts([st_a, st_b])
    assert obs.shape == (2, 2, 5, 5, 20)

    def grid(*cells):
        g = np.zeros((5, 5), dtype=np.int64)
        for (x, y), v in cells:
            g[x, y] = v
        return g

    expected = {
        0: {"onions_in_pot": grid(((3, 0), 2), ((4, 1), 3)),
            "onions_cook_time": grid(((4, 1), 7)),            # idle soup: 0; cooking: its tick
            "onion_soup_loc": grid(((2, 2), 1)),  # on a counter, not in a pot
            "onions": grid(((3, 3), 1)),
            "dishes": grid(((4, 2), 1))},
        1: {"onions_in_pot": grid(((3, 0), 3)),
            "onions_cook_time": grid(((3, 0), 20)),
            "onion_soup_loc": grid(),
            "onions": grid(),
            "dishes": grid(((1, 1), 1))},
    }
    for b, channels in expected.items():
        for view in (0, 1):
            for name, g in channels.items():
                np.testing.assert_array_equal(obs[b, view, :, :, C20[name]], g, err_msg=f"env {b} {name}")
    # the player layers are those of the 26-channel encoding
    np.testing.assert_array_equal(obs[..., :10], env.encode("lossless")[..., :10])
    # after one step the cooking soup's tick, and the channel, advance
    obs, *_ = env.step(np.full((2, 2), A_STAY))
    assert obs[0, 0, 4, 1, C20["onions_cook_time"]] == 8
    assert obs[1, 0, 3, 0, C20["onions_cook_time"]] == 20


def test_lossless_hand_state_equals_reference_encoding():
    from concordctl.envs.overcooked import reference as ref

    lay = "coordination_ring"
    st = state(lay, [chef((1, 1), NORTH, soup((1, 1), ONION3, 20)), chef((3, 3), SOUTH, "onion")],
               [soup((3, 0), ["onion"] * 2), soup((4, 1), ONION3, 7), item("dish", (4, 2))], timestep=370)
    env = OvercookedVecEnv(lay, num_envs=1)
    obs = env.set_state_dicts([st])
    enc = ref.reference_mdp(lay).lossless_state_encoding(ref.state_from_dict(st), horizon=400)
    for view in (0, 1):
        np.testing.assert_array_equal(obs[0, view], enc[view])
    assert obs[0, 0, :, :, C26["urgency"]].all()  # 30 steps left


# ------------------------------------------------------------------------------------------------
# input errors
# ------------------------------------------------------------------------------------------------
def _good():
    return state("cramped_room", [chef((1, 2), NORTH), chef((3, 1), NORTH)])


BAD_STATES = {
    "chef_on_counter": lambda d: d["players"][0].update(position=(0, 0)),
    "chef_outside_grid": lambda d: d["players"][0].update(position=(9, 9)),
    "chefs_on_one_tile": lambda d: d["players"][1].update(position=(1, 2)),
    "object_on_floor": lambda d: d["objects"].append(item("onion", (2, 2))),
    "onion_in_pot": lambda d: d["objects"].append(item("onion", (2, 0))),
    "two_objects_one_counter": lambda d: d["objects"].extend([item("onion", (0, 0)), item("dish", (0, 0))]),
    "soup_of_four": lambda d: d["objects"].append(soup((2, 0), ["onion"] * 4)),
    "soup_of_lettuce": lambda d: d["objects"].append(soup((2, 0), ["lettuce"])),
    "soup_past_cook_time": lambda d: d["objects"].append(soup((2, 0), ONION3, 25)),
    "bad_orientation": lambda d: d["players"][0].update(orientation=(1, 1)),
    "unknown_object": lambda d: d["players"][0].update(held_object=item("knife", (1, 2))),
    "one_player": lambda d: d["players"].pop(),
}


@pytest.mark.parametrize("case", sorted(BAD_STATES))
def test_set_state_dicts_rejects_bad_states(case):
    env = OvercookedVecEnv("cramped_room", num_envs=1)
    env.set_state_dicts([_good()])  # the good state loads
    d = _good()
    BAD_STATES[case](d)
    with pytest.raises(ConcordError):
        env.set_state_dicts([d])


@pytest.mark.parametrize("n", [0, 1, 3])
def test_set_state_dicts_needs_one_dict_per_env(n):
    env = OvercookedVecEnv("cramped_room", num_envs=2)
    with pytest.raises(ConcordError, match="2"):
        env.set_state_dicts([_good()] * n)


@pytest.mark.parametrize("actions", [
    np.zeros((2,), dtype=np.int64),                 # wrong shape
    np.zeros((2, 3), dtype=np.int64),
    np.zeros((3, 2), dtype=np.int64),
    np.array([[0, 6], [0, 0]]),                     # action 6
    np.array([[-1, 0], [0, 0]]),
    np.array([[0.0, 1.0], [2.0, 3.0]]),             # floats
    np.array([[True, False], [False, True]]),       # booleans are not actions either
], ids=["1d", "3_cols", "3_rows", "six", "negative", "float", "bool"])
def test_step_rejects_bad_actions(actions):
    env = OvercookedVecEnv("cramped_room", num_envs=2)
    before = env.get_state_dicts()
    with pytest.raises(ConcordError):
        env.step(actions)
    assert env.get_state_dicts() == before  # nothing happened


def test_step_accepts_other_integer_dtypes_and_lists():
    a = OvercookedVecEnv("cramped_room", num_envs=2)
    b = OvercookedVecEnv("cramped_room", num_envs=2)
    c = OvercookedVecEnv("cramped_room", num_envs=2)
    acts = np.array([[A_E, A_W], [A_N, A_INTERACT]])
    oa, *_ = a.step(acts)
    ob, *_ = b.step(acts.astype(np.int8))
    oc, *_ = c.step(acts.tolist())
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(oa, oc)


# ------------------------------------------------------------------------------------------------
# state dict round trip
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ALL_LAYOUTS)
def test_state_dict_round_trip(layout):
    rng = np.random.default_rng(5)
    env = OvercookedVecEnv(layout, num_envs=6, horizon=400, seed=2, random_start=True)
    p = [0.12, 0.12, 0.12, 0.12, 0.12, 0.40]
    for _ in range(120):
        env.step(rng.choice(6, size=(6, 2), p=p))
    dicts = env.get_state_dicts()
    assert any(d["objects"] or any(pl["held_object"] for pl in d["players"]) for d in dicts)
    other = OvercookedVecEnv(layout, num_envs=6, horizon=400)
    obs = other.set_state_dicts(dicts)
    assert other.get_state_dicts() == dicts
    np.testing.assert_array_equal(obs, env.encode("lossless"))
    np.testing.assert_array_equal(other.encode("lossless"), env.encode("lossless"))
    if layout not in TOMATO_LAYOUTS:
        np.testing.assert_array_equal(other.encode("lossless20"), env.encode("lossless20"))
    # and the two continue identically
    for _ in range(20):
        acts = rng.choice(6, size=(6, 2), p=p)
        oa, ra, _, _ = env.step(acts)
        ob, rb, _, _ = other.step(acts)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
    assert other.get_state_dicts() == env.get_state_dicts()


def test_state_dicts_are_the_reference_format():
    env = OvercookedVecEnv("cramped_room", num_envs=1)
    st = state("cramped_room", [chef((2, 1), NORTH, "dish"), chef((1, 2), WEST, "onion")],
               [soup((2, 0), ONION3, 9), item("onion", (0, 2))], timestep=17)
    env.set_state_dicts([st])
    from concordctl.envs.overcooked import reference as ref
    ref_dict = ref.state_from_dict(env.get_state_dicts()[0]).to_dict()
    assert canonical(ref_dict) == canonical(env.get_state_dicts()[0]) == canonical(st)


# ------------------------------------------------------------------------------------------------
# random starts keep each chef in its own part of the kitchen; user layouts
# ------------------------------------------------------------------------------------------------
def test_random_starts_stay_in_each_chefs_region():
    # forced_coordination: chef 1 starts at (3, 1) in the right corridor x = 3, chef 2 at (1, 2) in
    # the left one x = 1; the counters in column 2 separate them
    env = OvercookedVecEnv("forced_coordination", num_envs=64, seed=4, random_start=True)
    starts = [tuple(tuple(p["position"]) for p in d["players"]) for d in env.get_state_dicts()]
    right = {(3, 1), (3, 2), (3, 3)}
    left = {(1, 1), (1, 2), (1, 3)}
    assert {p0 for p0, _ in starts} == right
    assert {p1 for _, p1 in starts} == left


BONUS_YAML = """name: bonus_room
grid:
  - "XXPXX"
  - "O1 2T"
  - "X   X"
  - "XDXSX"
orders:
  - [onion, onion, onion]
  - [tomato, tomato, tomato]
bonus_orders:
  - [tomato, tomato, tomato]
"""


@pytest.mark.parametrize("ingredients,value", [(["tomato"] * 3, 40), (ONION3, 20)])
def test_bonus_orders_pay_double_in_a_user_layout(tmp_path, ingredients, value):
    path = tmp_path / "bonus_room.yaml"
    path.write_text(BONUS_YAML)
    p = str(path)
    env = OvercookedVecEnv(p, num_envs=1, auto_reset=False)
    env.set_state_dicts([state(p, [chef((3, 2), SOUTH, soup((3, 2), ingredients, 20)), chef((1, 1), NORTH)])])
    st = env.get_state_dicts()[0]  # carries the layout's bonus orders, which the reference reads
    assert st["bonus_orders"] == [{"ingredients": ("tomato",) * 3}]
    obs, reward, done, info = env.step(np.array([[A_INTERACT, A_STAY]]))
    assert reward[0] == value  # FACTS/reference: a bonus order pays order_bonus (2) times its value
    assert_matches_reference(p, st, [A_INTERACT, A_STAY], env, obs, reward, info)


NEW_DYNAMICS_YAML = """name: new_room
dynamics: new
grid:
  - "XXPXX"
  - "O1 2O"
  - "X   X"
  - "XDXSX"
orders:
  - [onion, onion]
  - [onion, onion, onion]
"""


def test_new_dynamics_cook_only_when_a_chef_starts_the_pot(tmp_path):
    path = tmp_path / "new_room.yaml"
    path.write_text(NEW_DYNAMICS_YAML)
    p = str(path)
    # a third onion does not start the pot
    st_full = state(p, [chef((2, 1), NORTH, "onion"), chef((1, 2), WEST)], [soup((2, 0), ["onion"] * 2)])
    # an empty hand on an idle soup of two starts it: it has cooked one tick after the step
    st_start = state(p, [chef((2, 1), NORTH), chef((1, 2), WEST)], [soup((2, 0), ["onion"] * 2)])
    env, obs, reward, done, info = engine_step(p, [st_full, st_start], [[A_INTERACT, A_STAY]] * 2)
    full, started = (d["objects"][0] for d in env.get_state_dicts())
    assert len(full["_ingredients"]) == 3 and full["cooking_tick"] == -1 and full["is_idle"]
    assert len(started["_ingredients"]) == 2 and started["cooking_tick"] == 1 and started["is_cooking"]
    for b, st in enumerate([st_full, st_start]):
        assert_matches_reference(p, st, [A_INTERACT, A_STAY], env, obs, reward, info, b=b)
