"""The SMAC-like combat simulator: unit mechanics on hand-made battles (shields then health, armour,
cooldown, range, death, win / loss / draw / timeout, reward scaling, shield regeneration), SMAC's
observation and state layout, determinism, auto-reset, parity with the plain-Python reference of
the same rules, the PettingZoo view and the ``env`` commands.

Hand-made battles are put in with ``CombatVecEnv.set_units``; units not named are dead (health 0)
and parked in a corner.  Times: a step is 8 ticks of 1/22.4 s; a marine's cooldown of 0.61 s is
13.7 ticks, so it fires at ticks 0, 14, 28, 42, ... (steps 0, 1, 3, 5, ...).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from concordctl.envs.combat import CombatVecEnv, get_map, map_names, parallel_env
from concordctl.envs.combat.reference import ReferenceCombat
from concordctl.errors import ConcordError

MAPS = ["3m", "4m", "2s1z", "2z1s"]
DT = 1 / 22.4
NOOP, STOP, NORTH, SOUTH, EAST, WEST, ATTACK = 0, 1, 2, 3, 4, 5, 6


def battle(map_name: str, pos: dict, health: dict | None = None, shield: dict | None = None,
           cooldown: dict | None = None, delay: dict | None = None, num_envs: int = 1, **kwargs) -> CombatVecEnv:
    """A battle with only the units in ``pos`` alive (unit index -> (x, y)), at full health and
    shield unless ``health`` / ``shield`` say otherwise (``delay``: seconds until shields
    regenerate, default 0)."""
    env = CombatVecEnv(map_name, num_envs=num_envs, auto_reset=kwargs.pop("auto_reset", False), **kwargs)
    U = env.n_units
    P = np.array([[1.0 + i, 1.0] for i in range(U)])
    H, S, C, R = np.zeros(U), env.shield_max.copy(), np.zeros(U), np.zeros(U)
    for i, p in pos.items():
        P[i], H[i] = p, env.health_max[i]
    for d, arr in ((health, H), (shield, S), (cooldown, C), (delay, R)):
        for i, v in (d or {}).items():
            arr[i] = v
    env.set_units(pos=P, health=H, shield=S, cooldown=C, shield_delay=R)
    return env


def hold(env: CombatVecEnv) -> np.ndarray:
    """Enemy actions that make every live enemy stand still (stop)."""
    return np.where(env.alive[:, env.n_allies:], STOP, NOOP)


# ---------------------------------------------------------------------------- maps and roles
def test_maps_roles_and_limits():
    assert map_names() == MAPS
    m3, m4, sz, zs = (get_map(n) for n in MAPS)
    assert (m3.ai_units, m3.teammate_units, m3.episode_limit) == ((0, 1), (2,), 60)
    assert (m4.ai_units, m4.teammate_units, m4.episode_limit) == ((0, 1), (2, 3), 60)
    assert sz.allies == sz.enemies == ("stalker", "stalker", "zealot") and sz.teammate_units == (2,)
    assert zs.allies == ("stalker", "zealot", "zealot") and zs.ai_units == (1, 2)
    assert sz.episode_limit == 120
    # SMAC's max_reward: enemy health + shield, 10 per enemy, 200
    assert m3.max_reward == 3 * 45 + 30 + 200
    assert sz.max_reward == 2 * 160 + 150 + 30 + 200
    with pytest.raises(ConcordError, match="3m"):
        get_map("5m")


def test_observation_and_state_sizes_are_smacs():
    # SMAC's 3m: obs 30, state 48 (with last actions); 2s3z-style maps carry shields and 2 type bits
    e3 = CombatVecEnv("3m", num_envs=2)
    assert (e3.obs_dim, e3.state_dim, e3.n_actions) == (30, 48, 9)
    assert e3.reset().shape == (2, 3, 30) and e3.get_state().shape == (2, 48)
    e4 = CombatVecEnv("4m")
    assert (e4.obs_dim, e4.state_dim) == (4 + 4 * 5 + 3 * 5 + 1, 4 * 4 + 4 * 3 + 4 * 10)
    es = CombatVecEnv("2s1z")
    assert (es.obs_dim, es.state_dim) == (4 + 3 * 8 + 2 * 8 + 4, 3 * 7 + 3 * 6 + 3 * 9)
    assert CombatVecEnv("3m", obs_last_action=True, state_last_action=False).obs_dim == 30 + 2 * 9


# ---------------------------------------------------------------------------- damage
def test_shields_absorb_first_then_health_loses_armour():
    # a stalker's blow on a stalker: 13 + 5 (armoured) = 18; 10 shield absorb 10, 8 - 1 armour reach health
    env = battle("2s1z", {0: (10, 16), 3: (15, 16)}, shield={3: 10})
    _, reward, done, _ = env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    assert env.shield[0, 3] == 0 and env.health[0, 3] == 73
    assert reward[0] == pytest.approx(17 / (700 / 20)) and not done[0]
    assert env.shield_delay[0, 3] == pytest.approx(10 - 7 * DT)  # regeneration waits 10 s from the hit
    # a full shield takes the whole blow, health is untouched
    env = battle("2s1z", {0: (10, 16), 3: (15, 16)})
    env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    assert (env.shield[0, 3], env.health[0, 3]) == (80 - 18, 80)


def test_blows_in_one_tick_are_pooled_armour_once_per_blow():
    # two stalkers fire in the same tick: 36 raw, 10 absorbed, 26 - 2 x 1 armour = 24 to health
    env = battle("2s1z", {0: (10, 16), 1: (10, 17), 3: (15, 16)}, shield={3: 10})
    env.step([[ATTACK, ATTACK, NOOP]], enemy_actions=hold(env))
    assert env.health[0, 3] == 80 - 24 and env.shield[0, 3] == 0


@pytest.mark.parametrize("attacker,target,expected", [
    (2, 5, 100 - 2 * (8 - 1)),   # zealot on zealot: two blows of 8, armour 1 each
    (2, 3, 80 - 2 * (8 - 1)),    # zealot on stalker: no bonus
    (0, 5, 100 - (13 - 1)),      # stalker on zealot (light): no bonus
])
def test_armour_and_bonus(attacker, target, expected):
    pos = {attacker: (10, 16), target: (10.9 if attacker == 2 else 15, 16)}
    env = battle("2s1z", pos, shield={target: 0})
    acts = np.full((1, 3), NOOP)
    acts[0, attacker] = ATTACK + target - 3
    env.step(acts, enemy_actions=hold(env))
    assert env.health[0, target] == expected


def test_cooldown_no_attack_until_it_has_run_down():
    env = battle("3m", {0: (10, 16), 3: (14, 16)})
    seen = []
    for _ in range(6):
        env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
        seen.append(env.health[0, 3])
    assert seen == [39, 33, 33, 27, 27, 21]  # shots at ticks 0, 14, 28, 42 (steps 0, 1, 3, 5)
    # a weapon 1 s from ready: nothing until tick 22 (step 2)
    env = battle("3m", {0: (10, 16), 3: (14, 16)}, cooldown={0: 1.0})
    seen = []
    for _ in range(3):
        env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
        seen.append(env.health[0, 3])
    assert seen == [45, 45, 39]
    assert env.get_state()[0, 1] == pytest.approx(env.cooldown[0, 0] * 22.4 / 15)  # SMAC's normalisation


def test_range_masked_beyond_six_and_no_damage():
    env = battle("3m", {0: (10, 16), 3: (16.5, 16)})  # 6.5 apart: beyond SMAC's shooting range
    assert not env.avail_actions()[0, 0, ATTACK]
    _, reward, _, info = env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    assert info["actions"][0, 0] == STOP  # an unavailable action acts as stop
    assert env.health[0, 3] == 45 and reward[0] == 0
    np.testing.assert_allclose(env.pos[0, 0], (10, 16))


def test_attack_in_shooting_range_walks_into_weapon_reach_then_fires():
    # 5.9 apart: available (<= 6) but beyond the marine's reach 5 + 2 x 0.375 = 5.75
    env = battle("3m", {0: (10, 16), 3: (15.9, 16)})
    assert env.avail_actions()[0, 0, ATTACK]
    env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    assert env.health[0, 3] == 39
    np.testing.assert_allclose(env.pos[0, 0], (10 + 5.9 - 5.75 + 1e-3, 16))  # stops 1e-3 inside reach
    # a zealot walks up to melee reach (0.1 + radii) and strikes (the target's shield kept at 0)
    env = battle("2s1z", {2: (10, 16), 5: (13, 16)}, shield={5: 0}, delay={5: 10})
    for _ in range(2):
        env.step([[NOOP, NOOP, ATTACK + 2]], enemy_actions=hold(env))
    assert env.health[0, 5] == 100 - 14
    assert env.pos[0, 5, 0] - env.pos[0, 2, 0] == pytest.approx(1.1 - 1e-3)


def test_moves_and_their_masks():
    env = battle("3m", {0: (0.5, 31.2), 3: (20, 16)})
    av = env.avail_actions()[0, 0]
    assert av.tolist()[:6] == [False, True, False, True, True, False]  # north and west would leave the map
    env = battle("3m", {0: (10, 16), 3: (25, 16)})
    env.step([[EAST, NOOP, NOOP]], enemy_actions=hold(env))
    np.testing.assert_allclose(env.pos[0, 0], (10 + 8 * 3.15 * DT, 16))
    env.step([[NORTH, NOOP, NOOP]], enemy_actions=hold(env))
    np.testing.assert_allclose(env.pos[0, 0], (10 + 8 * 3.15 * DT, 16 + 8 * 3.15 * DT))


def test_death_only_noop_and_dead_units_do_not_act():
    # a marine at 6 health dies to one shot; the kill pays 6 damage + 10
    env = battle("3m", {0: (10, 16), 1: (10, 18), 3: (14, 16), 4: (14, 18)}, health={3: 6})
    _, reward, done, _ = env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    assert not env.alive[0, 3] and not done[0]
    assert reward[0] == pytest.approx(16 / (365 / 20))
    assert not env.avail_actions()[0, 0, ATTACK] and not env.avail_actions()[0, 1, ATTACK]
    # a dead ally has only no-op; its actions do nothing and its observation is zeros
    av = env.avail_actions()[0, 2]
    assert av.tolist() == [True] + [False] * 8
    parked = env.pos[0, 2].copy()
    _, _, _, info = env.step([[STOP, STOP, EAST]], enemy_actions=hold(env))
    assert info["actions"][0, 2] == NOOP
    np.testing.assert_array_equal(env.pos[0, 2], parked)
    assert not env.get_obs()[0, 2].any()
    # an enemy killed in the tick it fires still lands that shot, then acts no more
    env = battle("3m", {0: (10, 16), 1: (10, 20), 3: (14, 16), 4: (20, 20)}, health={3: 6})
    env.step([[ATTACK, STOP, NOOP]], enemy_actions=[[ATTACK, STOP, NOOP]])
    assert env.health[0, 0] == 39 and not env.alive[0, 3]
    env.step([[STOP, STOP, NOOP]], enemy_actions=[[ATTACK, STOP, NOOP]])
    assert env.health[0, 0] == 39


# ---------------------------------------------------------------------------- ends and reward
def test_win_flag_and_reward_of_a_partial_win():
    env = battle("3m", {0: (10, 15), 1: (10, 16), 2: (10, 17), 3: (14, 15), 4: (14, 16), 5: (14, 17)},
                 health={3: 6, 4: 6, 5: 6}, auto_reset=True)
    _, reward, done, info = env.step([[ATTACK, ATTACK + 1, ATTACK + 2]], enemy_actions=hold(env))
    assert done[0] and info["won"][0] and not info["timeout"][0]
    assert reward[0] == pytest.approx((18 + 30 + 200) / (365 / 20))  # what was left of them, kills, win
    ep = info["episode"]
    assert ep["env_ids"].tolist() == [0] and ep["won"].tolist() == [True] and ep["length"].tolist() == [1]
    assert ep["return"][0] == pytest.approx(reward[0])
    assert ep["allies_alive"].tolist() == [3] and ep["enemies_alive"].tolist() == [0]


def test_loss_draw_and_timeout():
    # loss: the scripted enemy shoots the last ally
    env = battle("3m", {0: (10, 16), 3: (14, 16)}, health={0: 6})
    _, reward, done, info = env.step([[STOP, NOOP, NOOP]])
    assert done[0] and not info["won"][0] and reward[0] == 0
    # draw: the two last units kill each other in the same tick: over, not won, no win bonus
    env = battle("3m", {0: (10, 16), 3: (14, 16)}, health={0: 6, 3: 6})
    _, reward, done, info = env.step([[ATTACK, NOOP, NOOP]])
    assert done[0] and not info["won"][0] and not env.alive[0].any()
    assert reward[0] == pytest.approx(16 / (365 / 20))
    # timeout: the map's limit ends the episode, not won
    env = battle("3m", {0: (2, 2), 3: (30, 30)})
    env.set_units(timestep=59)
    _, _, done, info = env.step([[STOP, NOOP, NOOP]], enemy_actions=hold(env))
    assert done[0] and info["timeout"][0] and not info["won"][0]


def _kiting_policy(env: CombatVecEnv) -> np.ndarray:
    """Focus fire on the weakest enemy in range, advance east otherwise, and pull back a wounded
    ally that some enemy is closest to (wins most 3m battles against the scripted enemy)."""
    av = env.avail_actions()
    nA = env.n_allies
    hs = env.health[:, nA:] + env.shield[:, nA:]
    can = av[:, :, ATTACK:]
    best = np.argmax(np.where(can, -hs[:, None, :], -np.inf), 2)
    acts = np.where(can.any(2), ATTACK + best, np.where(av[:, :, EAST], EAST, STOP))
    d = np.where(env.alive[:, :nA, None], env._d_ae, np.inf)
    nearest = (np.argmin(d, 1)[:, None, :] == np.arange(nA)[None, :, None]).any(2)
    back = (env.health[:, :nA] < 0.5 * env.health_max[:nA]) & nearest & av[:, :, WEST]
    return np.where(av[:, :, NOOP], NOOP, np.where(back, WEST, acts))


def test_a_full_win_returns_20_and_no_return_exceeds_it():
    env = CombatVecEnv("3m", num_envs=64, seed=1)
    returns, won = [], []
    for _ in range(70):
        _, _, _, info = env.step(_kiting_policy(env))
        if "episode" in info:
            returns += info["episode"]["return"].tolist()
            won += info["episode"]["won"].tolist()
    returns, won = np.array(returns), np.array(won)
    assert won.sum() >= 20
    np.testing.assert_allclose(returns[won], 20.0, rtol=1e-12)  # all enemy health, 3 kills, the win
    assert returns.max() <= 20 + 1e-9 and (returns[~won] < 20).all()


def test_shields_regenerate_and_smacs_absolute_reward_pays_for_it():
    env = battle("2s1z", {0: (2, 2), 3: (30, 30)}, shield={0: 50, 3: 50})
    _, reward, _, _ = env.step([[STOP, NOOP, NOOP]], enemy_actions=hold(env))
    assert env.shield[0, 0] == pytest.approx(50 + 8 * 2 * DT)
    # SMAC takes |damage + kills|: the enemy's regeneration counts (as in SMAC)
    assert reward[0] == pytest.approx(8 * 2 * DT / 35)
    env.set_units([0], shield_delay=[[10, 0, 0, 10, 0, 0]])  # just hit: no regeneration for 10 s
    before = env.shield[0].copy()
    env.step([[STOP, NOOP, NOOP]], enemy_actions=hold(env))
    assert env.shield[0, 0] == before[0] and env.shield[0, 3] == before[3]


# ---------------------------------------------------------------------------- views
def test_hand_made_observation_and_state_values():
    env = battle("3m", {0: (10, 16), 1: (10, 19), 3: (13, 20), 4: (25, 16)}, health={3: 30})
    o = env.get_obs()[0, 0]
    enemy0 = [1, 5 / 9, 3 / 9, 4 / 9, 30 / 45]  # available (5 <= 6), distance, dx, dy / sight 9, health
    expected = [1, 1, 1, 1] + enemy0 + [0] * 5 + [0] * 5 + [1, 3 / 9, 0, 3 / 9, 1] + [0] * 5 + [1]
    np.testing.assert_allclose(o, np.array(expected, dtype=np.float32), rtol=1e-6)
    s = env.get_state()[0]
    np.testing.assert_allclose(s[:4], [1, 0, (10 - 16) / 32, 0], atol=1e-7)
    np.testing.assert_allclose(s[12:15], [30 / 45, (13 - 16) / 32, (20 - 16) / 32], rtol=1e-6)
    assert not s[21:].any()  # 3 allies x 4, 3 enemies x 3, then the last actions: none yet
    env.step([[ATTACK, STOP, NOOP]], enemy_actions=hold(env))
    la = env.get_state()[0, 21:].reshape(3, 9)
    assert la[0].argmax() == ATTACK and la[1].argmax() == STOP and la[2].argmax() == NOOP


def test_determinism_for_a_seed():
    def run(seed):
        env = CombatVecEnv("4m", num_envs=16, seed=seed)
        rng = np.random.default_rng(7)
        out = [env.get_obs()]
        for _ in range(40):
            av = env.avail_actions()
            out.append(env.step(np.argmax(rng.random(av.shape) * av, 2))[0])
        return np.stack(out), env.pos.copy()
    (a, pa), (b, pb), (c, _) = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pa, pb)
    assert not np.array_equal(a[0], c[0])
    env = CombatVecEnv("3m", num_envs=4, seed=0)
    first = env.reset(seed=11).copy()
    env.step(np.ones((4, 3), dtype=int))
    np.testing.assert_array_equal(env.reset(seed=11), first)
    d = np.abs(env.pos - env.start_pos)
    assert d.max() <= 0.5 and d.max() > 0  # SMAC-like small jitter around the formation


def test_auto_reset_and_frozen_battles():
    pos = {0: (10, 16), 3: (14, 16)}
    env = battle("3m", pos, health={3: 6}, num_envs=2, auto_reset=True)
    obs, reward, done, info = env.step([[ATTACK, NOOP, NOOP]] * 2, enemy_actions=hold(env))
    assert done.all() and info["episode"]["env_ids"].tolist() == [0, 1]
    assert (env.timestep == 0).all() and env.alive.all() and (env.health == env.health_max).all()
    np.testing.assert_array_equal(obs, env.get_obs())  # the new episodes' first observations
    # one env ends, the other goes on
    env = battle("3m", {0: (10, 16), 3: (14, 16), 4: (30, 30)}, health={3: 6}, num_envs=2, auto_reset=True)
    env.set_units([1], health=[[45, 0, 0, 45, 45, 0]])
    _, _, done, info = env.step([[ATTACK, NOOP, NOOP]] * 2, enemy_actions=hold(env))
    assert done.tolist() == [False, False]
    env.set_units([0], health=[[45, 0, 0, 0, 6, 0]], pos=[[10, 16]] * 3 + [[1, 1], [14, 16], [1, 2]])
    _, _, done, info = env.step([[ATTACK + 1, NOOP, NOOP]] * 2, enemy_actions=hold(env))
    assert done.tolist() == [True, False] and info["episode"]["env_ids"].tolist() == [0]
    assert env.timestep.tolist() == [0, 2]
    # without auto_reset a finished battle stays as it ended
    env = battle("3m", pos, health={3: 6})
    env.step([[ATTACK, NOOP, NOOP]], enemy_actions=hold(env))
    kept = env.pos.copy()
    _, reward, done, info = env.step([[EAST, NOOP, NOOP]], enemy_actions=hold(env))
    assert done[0] and reward[0] == 0 and "episode" not in info and env.timestep[0] == 1
    np.testing.assert_array_equal(env.pos, kept)


def test_scripted_enemy_goes_for_the_nearest_ally():
    env = battle("3m", {0: (10, 16), 1: (10, 25), 3: (20, 17)})
    env.step([[STOP, STOP, NOOP]])
    assert env.enemy_target[0, 0] == 0
    assert env.pos[0, 3, 0] < 20 and env.pos[0, 3, 1] < 17  # walking towards ally 0
    env = battle("3m", {0: (10, 16), 1: (10, 25), 3: (20, 17)}, enemy_sticky=True)
    env.step([[STOP, STOP, NOOP]])
    # now ally 1 is nearer, but ally 0 is still within sight: the sticky enemy keeps ally 0
    env.set_units([0], pos=np.concatenate([env.pos[0, :3], [[15, 21]], env.pos[0, 4:]]))
    env.enemy_target[0, 0] = 0
    env.step([[STOP, STOP, NOOP]])
    assert env.enemy_target[0, 0] == 0
    env = battle("3m", {0: (10, 16), 1: (10, 25), 3: (15, 21)})
    env.step([[STOP, STOP, NOOP]])
    assert env.enemy_target[0, 0] == 1


# ---------------------------------------------------------------------------- against the reference
@pytest.mark.parametrize("map_name,variant", [("3m", None), ("4m", None), ("2s1z", None), ("2z1s", None),
                                              ("2s1z", "enemy_actions"), ("3m", "sticky")])
def test_parity_with_the_plain_python_reference(map_name, variant):
    B = 12
    env = CombatVecEnv(map_name, num_envs=B, seed=5, auto_reset=False, enemy_sticky=variant == "sticky")
    refs = [ReferenceCombat(map_name, enemy_sticky=variant == "sticky") for _ in range(B)]
    rng = np.random.default_rng(2)
    kills = 0
    for _ in range(70):
        for b in range(B):
            refs[b].load(env, b)
        av = env.avail_actions()
        obs, state = env.get_obs(), env.get_state()
        for b in range(B):
            assert (np.array(refs[b].avail(), dtype=bool) == av[b]).all()
            np.testing.assert_array_equal(obs[b], np.array(refs[b].observe(), dtype=np.float32))
            np.testing.assert_array_equal(state[b], np.array(refs[b].state(), dtype=np.float32))
        acts = np.argmax(rng.random(av.shape) * (av + 0.05), 2)  # mostly available, a few not
        eacts = None
        if variant == "enemy_actions":  # walk west, attack whatever is available, sometimes anything
            eav = env._enemy_avail()
            eacts = np.where(eav[:, :, ATTACK:].any(2), ATTACK + np.argmax(eav[:, :, ATTACK:], 2), WEST)
            eacts = np.where(rng.random(eacts.shape) < 0.2, rng.integers(0, 6 + env.n_allies, eacts.shape), eacts)
        alive_before = env.alive.sum()
        _, reward, done, info = env.step(acts, enemy_actions=eacts)
        kills += alive_before - env.alive.sum()
        for b in range(B):
            out = refs[b].step(acts[b].tolist(), None if eacts is None else eacts[b].tolist())
            assert out["reward"] == reward[b]
            assert (out["done"], out["won"], out["timeout"]) == (done[b], info["won"][b], info["timeout"][b])
            assert out["actions"] == info["actions"][b].tolist()
            np.testing.assert_array_equal(np.stack([refs[b].x, refs[b].y], 1), env.pos[b])
            for name, arr in (("health", env.health), ("shield", env.shield), ("cooldown", env.cooldown),
                              ("delay", env.shield_delay)):
                np.testing.assert_array_equal(getattr(refs[b], name), arr[b], err_msg=name)
        if done.any():
            env.reset(env_ids=np.flatnonzero(done))
    assert kills > 0  # the rollouts saw fighting


# ---------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("map_name", MAPS)
def test_pettingzoo_api_and_seed(map_name):
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # PettingZoo reports API problems as warnings
        parallel_api_test(parallel_env(map_name), num_cycles=200)
        parallel_seed_test(lambda: parallel_env(map_name), num_cycles=100)


def test_pettingzoo_agents_masks_deaths_and_thin_view():
    env = parallel_env("4m")
    assert env.possible_agents == ["ai_0", "ai_1", "teammate_0", "teammate_1"]
    assert parallel_env("2z1s").possible_agents == ["teammate_0", "ai_0", "ai_1"]
    obs, infos = env.reset(seed=3)
    engine = CombatVecEnv("4m", num_envs=1, auto_reset=False)
    eobs = engine.reset(seed=3)
    for i, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(obs[a]["observation"], eobs[0, i])
        assert obs[a]["action_mask"].tolist() == engine.avail_actions()[0, i].astype(int).tolist()
        assert env.observation_space(a).contains(obs[a])
    assert env.state().shape == (engine.state_dim,)
    # a unit that dies is terminated and leaves the agents
    e = env.engine
    e.set_units(health=np.where(np.arange(8) == 1, 0.0, e.health[0]))
    obs, _, terms, _, _ = env.step({a: STOP for a in env.agents})
    assert terms["ai_1"] and not terms["ai_0"] and "ai_1" not in env.agents
    assert obs["ai_1"]["action_mask"].tolist() == [1] + [0] * 9
    # the episode limit truncates the live agents
    e.set_units(timestep=59)
    _, _, terms, truncs, _ = env.step({a: STOP for a in env.agents})
    assert all(truncs[a] for a in ("ai_0", "teammate_0", "teammate_1")) and env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})
    text = parallel_env("3m", render_mode="ansi")
    text.reset(seed=0)
    picture = text.render()
    assert len(picture.splitlines()) == 32 and 4 <= sum(c.isalnum() for c in picture) <= 6
    assert "M" in picture and "1" in picture and "m" in picture
    assert parallel_env("3m").render() is None


# ---------------------------------------------------------------------------- input errors
def test_input_errors():
    env = CombatVecEnv("3m", num_envs=2)
    with pytest.raises(ConcordError, match="shape"):
        env.step(np.zeros((2, 4), dtype=int))
    with pytest.raises(ConcordError, match="0..8"):
        env.step(np.full((2, 3), 9))
    with pytest.raises(ConcordError, match="integers"):
        env.step(np.zeros((2, 3)))
    with pytest.raises(ConcordError, match="health"):
        env.set_units(health=100)
    with pytest.raises(ConcordError, match="map"):
        env.set_units(pos=[40, 1])
    before = env.pos.copy()
    with pytest.raises(ConcordError):
        env.set_units(pos=[5, 5], health=-1)  # checked before anything changes
    np.testing.assert_array_equal(env.pos, before)


# ---------------------------------------------------------------------------- the env commands
def test_env_commands_know_the_combat_maps():
    from typer.testing import CliRunner

    from concordctl.cli.main import app

    runner = CliRunner()
    r = runner.invoke(app, ["env", "list", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    fams = {d["name"]: d["family"] for d in data}
    assert {n for n, f in fams.items() if f == "combat"} == set(MAPS)
    assert fams["coordination_ring"] == "overcooked"
    m3 = next(d for d in data if d["name"] == "3m")
    assert (m3["ai_units"], m3["teammate_units"], m3["episode_limit"], m3["obs_dim"]) == ([0, 1], [2], 60, 30)
    r = runner.invoke(app, ["env", "list", "--json", "--family", "combat"])
    assert [d["name"] for d in json.loads(r.output)] == MAPS
    r = runner.invoke(app, ["env", "show", "2s1z"])
    assert r.exit_code == 0 and "2s1z" in r.output and "teammate" in r.output and "zealot" in r.output
    r = runner.invoke(app, ["env", "bench", "--layout", "3m", "--num-envs", "8", "--steps", "3",
                            "--reference-steps", "10", "--repeats", "1", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert set(res) == {"layout", "num_envs", "engine_steps_per_s", "reference_steps_per_s", "ratio"}
    assert res["layout"] == "3m" and res["ratio"] == pytest.approx(res["engine_steps_per_s"] / res["reference_steps_per_s"])
