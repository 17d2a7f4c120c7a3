"""Play-time rules of zoo members (``concordctl.teammates.play.PlayRules``): Carroll et al. 2019's
"no waits" and "unblock if stuck", recorded in a policy's provenance (``play``).

What is checked: a chef that does not move takes a move after exactly ``unstuck_after`` steps
(one standing still, one pressing into a counter, which then tries another direction); with
``no_waits`` STAY is never chosen, sampled or greedy; with the rules off a policy plays as it
is; the rules travel through a zoo file; a record without ``play`` (an older zoo's) loads and
plays with no rules; a malformed ``play`` is refused with one error naming the field; games with
the rules are deterministic for a seed.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked.engine import NORTH, STAY
from concordctl.errors import ConcordError
from concordctl.learners.teamenv import OvercookedTeamEnv
from concordctl.teammates.play import CARROLL_RULES, PlayRules, Stillness, Team, play, rules_of
from concordctl.teammates.policies import CategoricalPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord, Zoo, ZooWriter

LAYOUT = "cramped_room"  # chef 1 starts at (3, 1) facing north, with a counter north of it


def fixed(action: int) -> CategoricalPolicy:
    logits = torch.full((6,), -30.0)
    logits[action] = 30.0
    return CategoricalPolicy(6, logits)


def run(team: Team, members: tuple[int, int], steps: int, envs: int = 16, seed: int = 0) -> np.ndarray:
    """Actions ``[steps, envs, 2]`` of ``team`` member ``members[s]`` in seat s, step by step."""
    env = OvercookedVecEnv(LAYOUT, num_envs=envs, horizon=steps + 1, obs=None, auto_reset=False)
    gen = torch.Generator().manual_seed(seed)
    still = Stillness(envs)
    out = []
    for _ in range(steps):
        still.observe(env.pos, env.ori)
        enc = env.encode("lossless")
        joint = np.stack([team.act(lambda k: enc, s, np.full(envs, members[s]), gen, still=still) for s in (0, 1)], 1)
        still.took(joint)
        env.step(joint)
        out.append(joint)
    return np.stack(out)


def test_a_chef_that_stays_moves_after_exactly_three_steps():
    team = Team([fixed(STAY), fixed(STAY)], ["lossless"] * 2, [None, PlayRules(unstuck_after=3)])
    acts = run(team, (0, 1), steps=6)
    assert (acts[:, :, 0] == STAY).all()  # no rules: stays for good
    assert (acts[:3, :, 1] == STAY).all()
    assert (acts[3, :, 1] < 4).all()  # the fourth action is a move
    assert len(np.unique(acts[3, :, 1])) > 1  # a random one


def test_a_chef_pressing_into_a_counter_tries_another_direction_after_three_steps():
    env = OvercookedVecEnv(LAYOUT, num_envs=1, obs=None, auto_reset=False)
    assert env.ori[0, 1] == NORTH
    team = Team([fixed(STAY), fixed(NORTH)], ["lossless"] * 2, [None, PlayRules(unstuck_after=3)])
    acts = run(team, (0, 1), steps=5)
    assert (acts[:3, :, 1] == NORTH).all()
    fourth = acts[3, :, 1]
    assert ((fourth < 4) & (fourth != NORTH)).all()  # a move it has not tried while stuck


def test_rules_off_plays_the_policy_as_it_is():
    team = Team([fixed(NORTH), fixed(STAY)], ["lossless"] * 2, [PlayRules(), PlayRules(no_waits=False)])
    acts = run(team, (0, 1), steps=8)
    assert (acts[:, :, 0] == NORTH).all() and (acts[:, :, 1] == STAY).all()


@pytest.mark.parametrize("greedy", [False, True])
def test_no_waits_never_stays(greedy):
    probs = torch.tensor([0.02, 0.02, 0.02, 0.02, 0.9, 0.02])
    team = Team([CategoricalPolicy(6, probs.log())], ["lossless"], [PlayRules(no_waits=True)])
    res = play(LAYOUT, team, np.zeros(8, dtype=int), team, np.zeros(8, dtype=int), horizon=50, seed=3, greedy=greedy)
    assert res.action_counts[..., STAY].sum() == 0
    assert res.action_counts.sum() == 8 * 2 * 50
    plain = Team([CategoricalPolicy(6, probs.log())], ["lossless"])
    res = play(LAYOUT, plain, np.zeros(8, dtype=int), plain, np.zeros(8, dtype=int), horizon=50, seed=3)
    assert res.action_counts[..., STAY].sum() > 0.8 * 8 * 2 * 50


def test_the_learners_team_env_applies_the_rules():
    team = Team([fixed(STAY)], ["lossless"], [CARROLL_RULES])
    env = OvercookedTeamEnv(LAYOUT, num_envs=8, horizon=20, team=team, seed=0)
    env.reset(np.zeros(8, dtype=int))
    tm = []
    for _ in range(20):
        env.record()
        tm.append(env.step(np.full((8, 1), STAY))[0][:, 0])
    tm = np.stack(tm)
    assert (tm != STAY).all()  # no waits: a STAY-only policy moves all the time


def test_games_with_rules_are_deterministic():
    team = Team([fixed(STAY), CategoricalPolicy(6)], ["lossless"] * 2, [CARROLL_RULES, CARROLL_RULES])
    a = play(LAYOUT, team, np.array([0, 1, 0]), team, np.array([1, 1, 0]), horizon=40, seed=5)
    b = play(LAYOUT, team, np.array([0, 1, 0]), team, np.array([1, 1, 0]), horizon=40, seed=5)
    np.testing.assert_array_equal(a.action_counts, b.action_counts)


def record(prov_extra: dict) -> PolicyRecord:
    net = CategoricalPolicy(6)
    return PolicyRecord(id=f"{LAYOUT}/bc-x/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance={"kind": "bc", "layout": LAYOUT, **prov_extra})


def test_rules_travel_through_a_zoo_file_and_old_records_have_none(tmp_path):
    path = tmp_path / "z.h5"
    old = record({})
    old.id = f"{LAYOUT}/old/final"
    with ZooWriter(path) as w:
        w.put(record({"play": CARROLL_RULES.to_dict()}))
        w.put(old)
    with Zoo(path) as z:
        new_rec, old_rec = z.policy(f"{LAYOUT}/bc-x/final"), z.policy(f"{LAYOUT}/old/final")
    assert rules_of(new_rec) == PlayRules(no_waits=True, unstuck_after=3)
    assert rules_of(old_rec) == PlayRules() and not rules_of(old_rec).active
    team = Team.from_records([new_rec, old_rec])
    assert team.rules == [CARROLL_RULES, PlayRules()] and team.needs_stillness


@pytest.mark.parametrize("play_field, word", [({"no_waits": 1}, "no_waits"), ({"unstuck_after": -1}, "unstuck_after"),
                                              ({"unstuck": 3}, "unstuck"), ("yes", "play")])
def test_a_malformed_play_record_is_refused(tmp_path, play_field, word):
    with pytest.raises(ConcordError, match=word):
        with ZooWriter(tmp_path / "z.h5") as w:
            w.put(record({"play": play_field}))
    assert not (tmp_path / "z.h5").exists()
