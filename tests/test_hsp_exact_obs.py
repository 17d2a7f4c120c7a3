"""``encode("lossless20")`` is HSP's old-format 20-channel observation, hiding rule included.

HSP's old environment (the one its 20-channel partners were trained in) lists a state's objects by
type as ``unowned_objects_by_type.copy()`` followed by ``.update(player_objects_by_type)``.  A dict
update replaces a type's whole list, so while a chef holds an onion, a dish or a soup, every object
of that type that is not held (on a counter, or a soup in a pot) is missing from the observation.

The expectations here come from that definition, written again in this file
(:func:`hsp_old_encoding`, from the engine's state dicts, not from the engine's encoder): a few
hand-built states where the rule matters, checked channel by channel, and many states reached by
random play on the two 20-channel layouts of the paper, checked whole, through ``encode`` and
through ``decode`` of the stored codes (what the learners feed their teammates).
"""

from __future__ import annotations

import functools
from collections import defaultdict

import numpy as np
import pytest
from conftest import A_INTERACT, A_STAY, EAST, NORTH, SOUTH, WEST, chef, item, soup, state

from concordctl.envs.overcooked import LOSSLESS20_CHANNELS, OvercookedVecEnv, get_layout

C20 = {name: i for i, name in enumerate(LOSSLESS20_CHANNELS)}
ONION3 = ["onion"] * 3
RING = "coordination_ring"  # 5 x 5; pots (3, 0) and (4, 1); counters (2, 2), (4, 2), (0, 1), ...
OBJECT_CHANNELS = ("onions_in_pot", "onions_cook_time", "onion_soup_loc", "dishes", "onions")


# ------------------------------------------------------------------------------------------------
# HSP's definition, from a state dict
# ------------------------------------------------------------------------------------------------
HSP_DIRECTIONS = (NORTH, SOUTH, EAST, WEST)  # Direction.ALL_DIRECTIONS, index = channel order


def hsp_old_encoding(layout: str, sd: dict, hide: bool = True) -> np.ndarray:
    """Both chefs' 20-channel observations ``[2, W, H, 20]`` as HSP's old ``lossless_state_encoding``
    makes them; ``hide=False``: every object shown (what the engine did before the rule)."""
    lay = get_layout(layout)
    W, H = lay.width, lay.height
    tiles = {(x, y): c for y, row in enumerate(lay.terrain) for x, c in enumerate(row)}
    pots = {p for p, c in tiles.items() if c == "P"}
    players = sd["players"]
    # an object as the old env keeps it: name, position, and a soup's (type, count, cook time)
    unowned: dict[str, list] = defaultdict(list)
    for o in sd["objects"]:
        unowned[o["name"]].append(o)
    held: dict[str, list] = defaultdict(list)
    for p in players:
        if p["held_object"] is not None:  # a held object is where its chef stands
            held[p["held_object"]["name"]].append({**p["held_object"], "position": p["position"]})
    if hide:
        by_type = unowned.copy()
        by_type.update(held)  # all_objects_by_type: a held type's list replaces the unowned one
    else:
        by_type = defaultdict(list, {k: unowned[k] + held[k] for k in set(unowned) | set(held)})
    all_objects = functools.reduce(lambda a, b: a + b, list(by_type.values()) + [[], []])

    def layer(positions_values):
        g = np.zeros((W, H))
        for (x, y), v in positions_values:
            g[x, y] += v
        return g

    views = []
    for me in (0, 1):
        order = (me, 1 - me)
        layers = [layer([(players[i]["position"], 1)]) for i in order]
        for i in order:
            heading = HSP_DIRECTIONS.index(tuple(players[i]["orientation"]))
            layers += [layer([(players[i]["position"], 1)] if d == heading else []) for d in range(4)]
        for tile in "PXODS":  # pot, counter, onion dispenser, dish dispenser, serving
            layers.append(layer([(p, 1) for p, c in tiles.items() if c == tile]))
        var = {k: np.zeros((W, H)) for k in OBJECT_CHANNELS}
        for o in all_objects:
            pos = tuple(o["position"])
            if o["name"] == "soup":
                names = [i["name"] if isinstance(i, dict) else i for i in o["_ingredients"]]
                assert set(names) <= {"onion"}, "the old format has onion soups only"
                num, cook_time = len(names), max(int(o["cooking_tick"]), 0)  # old state: (onion, num, cook time)
                if pos in pots:
                    var["onions_in_pot"] += layer([(pos, num)])
                    var["onions_cook_time"] += layer([(pos, cook_time)])
                else:
                    var["onion_soup_loc"] += layer([(pos, 1)])
            elif o["name"] == "dish":
                var["dishes"] += layer([(pos, 1)])
            elif o["name"] == "onion":
                var["onions"] += layer([(pos, 1)])
            else:
                raise ValueError(o["name"])
        views.append(np.stack(layers + [var[k] for k in OBJECT_CHANNELS], axis=-1))
    return np.stack(views)


# ------------------------------------------------------------------------------------------------
# hand-built states
# ------------------------------------------------------------------------------------------------
def grid(*cells, W: int = 5, H: int = 5) -> np.ndarray:
    g = np.zeros((W, H), dtype=np.int64)
    for (x, y), v in cells:
        g[x, y] = v
    return g


def encode_states(states: list[dict], layout: str = RING) -> tuple[OvercookedVecEnv, np.ndarray]:
    env = OvercookedVecEnv(layout, num_envs=len(states), obs="lossless20", auto_reset=False)
    return env, env.set_state_dicts(states)


def assert_channels(obs: np.ndarray, expected: dict[str, np.ndarray], what: str) -> None:
    for view in (0, 1):  # the object channels are the same from both points of view
        for name, g in expected.items():
            np.testing.assert_array_equal(obs[view, :, :, C20[name]], g, err_msg=f"{what}, view {view}: {name}")


def test_a_held_dish_hides_the_dishes_on_counters_until_it_is_put_down():
    # chef 0 at (3, 2) facing the empty counter (4, 2) with a dish; a dish on the counter (2, 2), an onion on (0, 1)
    st = state(RING, [chef((3, 2), EAST, "dish"), chef((1, 1), NORTH)],
               [item("dish", (2, 2)), item("onion", (0, 1))])
    env, obs = encode_states([st])
    assert_channels(obs[0], {"dishes": grid(((3, 2), 1)),  # the held dish only
                             "onions": grid(((0, 1), 1))}, "dish held")  # nobody holds an onion: shown
    full = env.encode("lossless")  # the 26-channel encoding shows every dish
    assert full[0, 0, 2, 2, 22] == 1 and full[0, 0, 3, 2, 22] == 1
    obs, *_ = env.step(np.array([[A_INTERACT, A_STAY]]))  # the dish goes onto (4, 2): nothing held now
    assert_channels(obs[0], {"dishes": grid(((2, 2), 1), ((4, 2), 1)), "onions": grid(((0, 1), 1))}, "dish put down")


def test_a_held_soup_hides_the_soups_in_pots_and_on_counters():
    st = state(RING, [chef((1, 1), NORTH, soup((1, 1), ONION3, 20)), chef((3, 3), SOUTH, "dish")],
               [soup((3, 0), ONION3, 7), soup((4, 1), ["onion"] * 2), soup((2, 2), ONION3, 20), item("onion", (4, 2))])
    _, obs = encode_states([st])
    assert_channels(obs[0], {"onions_in_pot": grid(), "onions_cook_time": grid(),  # pots look empty
                             "onion_soup_loc": grid(((1, 1), 1)),  # the held soup, not the one on (2, 2)
                             "dishes": grid(((3, 3), 1)), "onions": grid(((4, 2), 1)),
                             "pot_loc": grid(((3, 0), 1), ((4, 1), 1))}, "soup held")
    # the same kitchen with the soup served: the pots and the counter soup are back
    st["players"][0]["held_object"] = None
    _, obs = encode_states([st])
    assert_channels(obs[0], {"onions_in_pot": grid(((3, 0), 3), ((4, 1), 2)), "onions_cook_time": grid(((3, 0), 7)),
                             "onion_soup_loc": grid(((2, 2), 1))}, "nothing held")


def test_a_held_onion_hides_the_onions_on_counters_and_two_held_onions_both_show():
    objects = [item("onion", (0, 1)), item("onion", (2, 2)), item("dish", (4, 2)), soup((3, 0), ["onion"])]
    one = state(RING, [chef((1, 1), NORTH), chef((3, 3), SOUTH, "onion")], objects)
    two = state(RING, [chef((1, 1), NORTH, "onion"), chef((3, 3), SOUTH, "onion")], objects)
    _, obs = encode_states([one, two])
    pots = {"onions_in_pot": grid(((3, 0), 1)), "dishes": grid(((4, 2), 1))}  # other types: untouched
    assert_channels(obs[0], {"onions": grid(((3, 3), 1)), **pots}, "one onion held")
    assert_channels(obs[1], {"onions": grid(((1, 1), 1), ((3, 3), 1)), **pots}, "two onions held")
    # a dish in one hand and a soup in the other: both rules at once, the onions untouched
    mixed = state(RING, [chef((1, 1), NORTH, "dish"), chef((3, 3), SOUTH, soup((3, 3), ONION3, 20))],
                  objects + [item("dish", (0, 0)), soup((4, 1), ONION3, 3)])
    _, obs = encode_states([mixed])
    assert_channels(obs[0], {"onions": grid(((0, 1), 1), ((2, 2), 1)), "dishes": grid(((1, 1), 1)),
                             "onions_in_pot": grid(), "onions_cook_time": grid(),
                             "onion_soup_loc": grid(((3, 3), 1))}, "dish and soup held")


@pytest.mark.parametrize("held", ["onion", "dish", "soup"])
def test_hand_states_equal_the_definition_in_both_views(held):
    obj = soup((1, 2), ONION3, 20) if held == "soup" else held
    st = state(RING, [chef((1, 2), WEST, obj), chef((2, 1), EAST)],
               [item("onion", (0, 1)), item("dish", (2, 2)), soup((2, 0), ONION3, 20), soup((3, 0), ONION3, 12),
                soup((4, 1), ["onion"])])
    env, obs = encode_states([st])
    want = hsp_old_encoding(RING, env.get_state_dicts()[0])
    np.testing.assert_array_equal(obs[0], want)
    assert not np.array_equal(want, hsp_old_encoding(RING, env.get_state_dicts()[0], hide=False))  # it matters


# ------------------------------------------------------------------------------------------------
# random reachable states on the paper's two 20-channel layouts
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ["coordination_ring", "asymmetric_advantages_s8"])
def test_random_play_states_equal_the_definition(layout):
    B, steps, every = 48, 600, 6
    env = OvercookedVecEnv(layout, num_envs=B, horizon=300, seed=3, obs=None, random_start=True)
    rng = np.random.default_rng(11)
    checked = hidden = 0
    hidden_types: set[str] = set()
    for t in range(steps):
        env.step(rng.choice(6, size=(B, 2), p=[0.125, 0.125, 0.125, 0.125, 0.1, 0.4]))
        if t % every:
            continue
        got = env.encode("lossless20")
        decoded = env.decode(env.codes().astype(np.int16), env.timestep, "lossless20")  # as buffers store them
        np.testing.assert_array_equal(decoded, got)
        for b, sd in enumerate(env.get_state_dicts()):
            want = hsp_old_encoding(layout, sd)
            np.testing.assert_array_equal(got[b], want, err_msg=f"{layout} step {t} env {b}: {sd}")
            checked += 1
            if not np.array_equal(want, hsp_old_encoding(layout, sd, hide=False)):
                hidden += 1
                lying = {o["name"] for o in sd["objects"]}
                hidden_types |= {p["held_object"]["name"] for p in sd["players"]
                                 if p["held_object"] and p["held_object"]["name"] in lying}
    print(f"{layout}: {checked} states, {hidden} of them with objects hidden (types {sorted(hidden_types)})")
    assert checked == B * len(range(0, steps, every))
    assert hidden > checked // 10  # the rule is exercised, not only the easy states
    assert hidden_types >= {"onion", "dish"}
