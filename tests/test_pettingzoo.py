"""The PettingZoo ``ParallelEnv``: PettingZoo's own API and seed checks on every layout, the
truncation at the horizon, and that it is a thin view of the engine (same observations and
rewards as a batch of one stepped with the same actions)."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from concordctl.envs.overcooked import OvercookedVecEnv, get_layout, layout_names, parallel_env

ALL_LAYOUTS = sorted(layout_names())
AGENTS = ["chef_0", "chef_1"]


@pytest.mark.parametrize("layout", ALL_LAYOUTS)
def test_pettingzoo_parallel_api(layout):
    # a short horizon so that the API test also sees episodes end
    parallel_api_test(parallel_env(layout=layout, horizon=30), num_cycles=100)


@pytest.mark.parametrize("layout", ALL_LAYOUTS)
def test_pettingzoo_parallel_seed(layout):
    parallel_seed_test(lambda: parallel_env(layout=layout, random_start=True), num_cycles=50)


@pytest.mark.parametrize("layout", ["coordination_ring", "open_asymmetric_advantages"])
def test_reset_seed_is_deterministic_and_seeds_differ(layout):
    """Deterministic: reset(seed=s) gives the same random start every time; different seeds
    give different starts for at least one of ten seeds."""
    env = parallel_env(layout=layout, random_start=True)
    first = {}
    for s in range(10):
        obs, infos = env.reset(seed=s)
        again, _ = parallel_env(layout=layout, random_start=True).reset(seed=s)
        for a in AGENTS:
            np.testing.assert_array_equal(obs[a], again[a])
        first[s] = obs["chef_0"]
    assert any(not np.array_equal(first[0], first[s]) for s in range(1, 10))


def test_spaces_and_agents():
    env = parallel_env(layout="many_orders", horizon=10)
    lay = get_layout("many_orders")
    assert env.possible_agents == AGENTS
    assert env.agents == []
    obs, infos = env.reset(seed=0)
    assert env.agents == AGENTS
    assert set(infos) == set(AGENTS)
    for a in AGENTS:
        assert env.observation_space(a).shape == (lay.width, lay.height, 26)
        assert env.action_space(a).n == 6
        assert env.observation_space(a).contains(obs[a])
    env20 = parallel_env(layout="coordination_ring", obs="lossless20")
    assert env20.observation_space("chef_0").shape == (5, 5, 20)


@pytest.mark.parametrize("horizon", [1, 7])
def test_episode_truncates_exactly_at_the_horizon(horizon):
    env = parallel_env(layout="cramped_room", horizon=horizon)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(1, horizon + 1):
        assert env.agents == AGENTS
        obs, rewards, terms, truncs, infos = env.step({a: int(rng.integers(6)) for a in env.agents})
        assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos) == set(AGENTS)
        assert terms == {a: False for a in AGENTS}  # Overcooked has no terminal states
        assert truncs == {a: t == horizon for a in AGENTS}
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({a: 4 for a in AGENTS})
    env.reset()
    assert env.agents == AGENTS


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_the_wrapper_is_a_thin_view_of_the_engine(weight):
    layout, horizon = "cramped_room", 60
    env = parallel_env(layout=layout, horizon=horizon, shaped_reward_weight=weight)
    engine = OvercookedVecEnv(layout, num_envs=1, horizon=horizon, auto_reset=False)
    obs, _ = env.reset(seed=3)
    eobs = engine.reset(seed=3)
    for i, a in enumerate(AGENTS):
        np.testing.assert_array_equal(obs[a], eobs[0, i])
    rng = np.random.default_rng(9)
    shaped_total = 0.0
    for t in range(horizon):
        acts = rng.choice(6, size=2, p=[0.12, 0.12, 0.12, 0.12, 0.12, 0.40])
        obs, rewards, terms, truncs, infos = env.step({a: int(acts[i]) for i, a in enumerate(AGENTS)})
        eobs, ereward, edone, einfo = engine.step(acts[None, :])
        shaped = einfo["shaped_reward_by_agent"][0]
        shaped_total += float(shaped.sum())
        for i, a in enumerate(AGENTS):
            np.testing.assert_array_equal(obs[a], eobs[0, i])
            assert rewards[a] == pytest.approx(float(ereward[0]) + weight * float(shaped[i]))
            assert infos[a]["shaped_reward"] == float(shaped[i])
            assert infos[a]["sparse_reward"] == float(einfo["sparse_reward_by_agent"][0, i])
            assert truncs[a] == bool(edone[0])
        np.testing.assert_array_equal(env.state(), engine.encode("lossless")[0, 0])
    assert shaped_total > 0  # the actions did something that the rewards had to track
    assert env.agents == []


def test_observations_are_not_overwritten_by_later_steps():
    env = parallel_env(layout="cramped_room", horizon=50)
    obs0, _ = env.reset(seed=0)
    kept = {a: o.copy() for a, o in obs0.items()}
    obs1, *_ = env.step({"chef_0": 1, "chef_1": 3})  # both chefs move: the observation changes
    for a in AGENTS:
        np.testing.assert_array_equal(obs0[a], kept[a])
        assert not np.array_equal(obs1[a], kept[a])


def test_render_ansi():
    env = parallel_env(layout="cramped_room", render_mode="ansi")
    env.reset()
    text = env.render()
    rows = text.splitlines()
    assert len(rows) == 4 and all(len(r) == 5 for r in rows)
    assert rows[0] == "XXPXX"
    assert parallel_env(layout="cramped_room").render() is None
    with pytest.raises(ValueError):
        parallel_env(layout="cramped_room", render_mode="rgb_array")
