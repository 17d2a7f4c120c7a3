"""Scripted role teammates (concordctl.teammates.scripted): plans checked against the engine's own state
dicts, pairs that deliver, records in the zoo, refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked.engine import DIRECTIONS, EVENT_NAMES
from concordctl.errors import ConcordError
from concordctl.teammates import policies
from concordctl.teammates.play import Team, play
from concordctl.teammates.scripted import INTERACT, ROLES, STAY, ScriptedPolicy, plan, scripted_records
from concordctl.teammates.store import Zoo, ZooWriter

LAYOUT = "cramped_room"
EV = {n: i for i, n in enumerate(EVENT_NAMES)}


def _faced(layout, state: dict, chef: int) -> tuple[str, dict | None]:
    """What chef ``chef`` faces (terrain letter) and the object lying there, from a state dict."""
    p = state["players"][chef]
    x, y = p["position"][0] + p["orientation"][0], p["position"][1] + p["orientation"][1]
    obj = next((o for o in state["objects"] if tuple(o["position"]) == (x, y)), None)
    return layout.terrain[y][x], obj


def test_planned_actions_follow_the_roles_on_played_states():
    """Over many states of a feeder and a server playing (with random moves mixed in), every
    planned interact is one the role allows, and the interacts the roles need are always planned."""
    env = OvercookedVecEnv(LAYOUT, num_envs=16, obs=None, auto_reset=False, seed=3)
    env.reset()
    lay = env.layout
    rng = np.random.default_rng(0)
    checked = {"feed": 0, "serve": 0, "pickup": 0}
    for _ in range(300):
        obs = env.encode()
        a = np.stack([plan(obs[:, 0], "onion"), plan(obs[:, 1], "dish")], axis=1)
        for b, state in enumerate(env.get_state_dicts()):
            for chef, role in ((0, "onion"), (1, "dish")):
                held = (state["players"][chef]["held_object"] or {}).get("name")
                terr, obj = _faced(lay, state, chef)
                foreign = held in (("dish", "soup") if role == "onion" else ("onion",))
                if a[b, chef] == INTERACT and foreign:
                    assert terr == "X" and obj is None  # a stray object (a random move took it) goes on a free counter
                elif a[b, chef] == INTERACT:
                    if role == "onion":
                        assert terr in "OP", (terr, held)  # onions from a dispenser, into a pot
                        assert held in (None, "onion") and not (held is None and terr == "P")
                    else:
                        assert terr in "DPS" and held != "onion", (terr, held)
                        if terr == "P":
                            assert held == "dish" and obj is not None and obj["is_ready"]
                pot_ok = terr == "P" and (obj is None or (obj["is_idle"] and len(obj["_ingredients"]) < 3))
                if role == "onion" and held == "onion" and pot_ok:
                    assert a[b, chef] == INTERACT
                    checked["feed"] += 1
                if role == "dish" and held == "dish" and terr == "P" and obj is not None and obj["is_ready"]:
                    assert a[b, chef] == INTERACT
                    checked["pickup"] += 1
                if role == "dish" and held == "soup" and terr == "S":
                    assert a[b, chef] == INTERACT
                    checked["serve"] += 1
                if role == "dish" and held == "dish" and terr == "P" and obj is not None and obj["is_cooking"]:
                    assert a[b, chef] == STAY  # waits for the soup
        noise = rng.random(a.shape) < 0.2
        a[noise] = rng.integers(0, 6, noise.sum())
        env.step(a)
    assert min(checked.values()) > 0, checked  # every rule was exercised


def test_moves_lead_to_the_goal():
    """From its start (1, 2) a feeder takes the shortest way to an onion: north, turn west, interact;
    then it carries the onion to the pot at (2, 0): east, turn north, interact."""
    env = OvercookedVecEnv(LAYOUT, num_envs=1, obs=None, auto_reset=False)
    env.reset()
    assert env.get_state_dicts()[0]["players"][0]["position"] == (1, 2)
    actions = []
    for _ in range(6):
        actions.append(int(plan(env.encode()[:, 0], "onion")[0]))
        env.step(np.array([[actions[-1], STAY]]))
    assert actions == [0, 3, INTERACT, 2, 0, INTERACT]
    pot = next(o for o in env.get_state_dicts()[0]["objects"] if o["position"] == (2, 0))
    assert len(pot["_ingredients"]) == 1


def test_complementary_roles_deliver_and_alike_roles_do_not():
    team = Team([ScriptedPolicy(r) for r in ROLES], ["lossless"] * 3)
    feed_serve = play(LAYOUT, team, np.zeros(32, int), team, np.ones(32, int), seed=1)
    assert feed_serve.sparse_return.mean() >= 40  # two soups or more per episode on average
    ev = feed_serve.event_counts.sum(0)  # [2, 25]
    assert ev[0, EV["potting_onion"]] > 10 * max(ev[1, EV["potting_onion"]], 1)
    assert ev[1, EV["soup_delivery"]] > 0 and ev[0, EV["soup_delivery"]] <= ev[1, EV["soup_delivery"]] / 10
    for r in (0, 1):  # two feeders or two servers never finish a soup
        alike = play(LAYOUT, team, np.full(8, r), team, np.full(8, r), seed=1, horizon=200)
        assert alike.sparse_return.max() == 0
    both = play(LAYOUT, team, np.full(16, 2), team, np.full(16, 2), seed=1)
    assert both.sparse_return.mean() >= 40


def test_logits_give_the_plan_probability_p_plan_and_are_deterministic():
    env = OvercookedVecEnv(LAYOUT, num_envs=4, obs=None, auto_reset=False)
    env.reset()
    obs = torch.from_numpy(env.encode()[:, 0]).float()
    net = ScriptedPolicy("dish", p_plan=0.7)
    probs = torch.softmax(net(obs), -1)
    top = probs.max(-1).values
    assert torch.allclose(top, torch.full_like(top, 0.7 + 0.3 / 6), atol=1e-5)
    assert torch.equal(net(obs), net(obs))
    assert torch.equal(probs.argmax(-1), torch.from_numpy(plan(obs.numpy(), "dish")))


def test_records_round_trip_through_a_zoo(tmp_path):
    recs = scripted_records(LAYOUT, episodes=8)
    assert [r.id for r in recs] == [f"{LAYOUT}/script-{r}" for r in ROLES]
    onion = recs[0]
    assert onion.kind == "scripted" and onion.checkpoint is None and onion.params == {}
    assert onion.stats["sparse_return"]["mean"] == 0  # a feeder alone delivers nothing
    assert onion.stats["partner_sparse_return"]["script-dish"]["mean"] > 0
    path = tmp_path / "z.h5"
    with ZooWriter(path) as w:
        for r in recs:
            w.put(r)
    with Zoo(path) as z:
        got = z.policy(f"{LAYOUT}/script-dish")
    assert got.architecture == {"class": "script", "role": "dish", "p_plan": 0.8, "n_actions": 6}
    env = OvercookedVecEnv(LAYOUT, num_envs=3, obs=None, auto_reset=False)
    env.reset()
    obs = torch.from_numpy(env.encode()[:, 1]).float()
    assert torch.equal(got.network()(obs), recs[1].network()(obs))


@pytest.mark.parametrize("arch, msg", [
    ({"class": "script", "role": "chef", "p_plan": 0.8, "n_actions": 6}, "role 'chef' is not one of onion, dish, all"),
    ({"class": "script", "role": "dish", "p_plan": 0.0, "n_actions": 6}, "p_plan must be in (0, 1]"),
    ({"class": "script", "role": "dish", "p_plan": 0.8, "n_actions": 4}, "n_actions"),
    ({"class": "script", "role": "dish", "n_actions": 6}, "no 'p_plan'"),
])
def test_bad_architecture_records_are_refused(arch, msg):
    with pytest.raises(ConcordError, match="policy x") as exc:
        policies.build(arch, "policy x")
    assert msg in str(exc.value)


def test_needs_the_lossless_encoding():
    with pytest.raises(ConcordError, match="26-channel lossless"):
        ScriptedPolicy("onion")(torch.zeros(2, 5, 4, 20))


def test_directions_match_the_engine():
    from concordctl.teammates import scripted

    assert scripted._DIRS == DIRECTIONS


def test_zoo_build_scripted_from_the_command_line(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "z.h5"

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                              timeout=300)

    r = cli("zoo", "build", "--layout", LAYOUT, "--scripted", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = json.loads(cli("zoo", "list", "--zoo", str(out), "--json").stdout)
    assert sorted(x["id"] for x in rows) == sorted(f"{LAYOUT}/script-{r}" for r in ROLES)
    assert {x["kind"] for x in rows} == {"scripted"}
    stamp = out.stat().st_mtime_ns
    r = cli("zoo", "build", "--layout", LAYOUT, "--scripted", "--out", str(out))
    assert r.returncode == 0 and "already built" in r.stdout and out.stat().st_mtime_ns == stamp
