"""The 2019 human-human Overcooked trials: safe loading, structure, and agreement with the reference.

The reference is the PyPI ``overcooked`` package (old dynamics). These tests do not need the
project's engine; the engine replay test at the bottom is slow-marked and skips without it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import pickle
from collections import Counter

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
mdp_mod = pytest.importorskip("overcooked.mdp.overcooked_mdp")
actions_mod = pytest.importorskip("overcooked.mdp.actions")

from concordctl.envs.overcooked import human_data as hd  # noqa: E402
from concordctl.errors import ConcordError  # noqa: E402

OvercookedGridworld = mdp_mod.OvercookedGridworld
OvercookedState = mdp_mod.OvercookedState
Action = actions_mod.Action

if importlib.util.find_spec("overcooked_ai_py") is None:  # pragma: no cover
    pytest.skip("overcooked-ai (the human data) is not installed", allow_module_level=True)

# our layout name -> the PyPI overcooked package's layout with the same grid and onion-only order
REF_LAYOUT = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymmetric_advantages",
    "coordination_ring": "coordination_ring",
    "forced_coordination": "forced_coordination",
    "counter_circuit": "counter_circuit_o_1order",
}


def ref_mdp(layout: str):
    # Recipe configuration is global in the reference: build the mdp right before using it
    return OvercookedGridworld.from_layout_name(REF_LAYOUT[layout], old_dynamics=True)


def ref_step(mdp, state_dict: dict, action_pair) -> tuple[dict, float]:
    state = OvercookedState.from_dict(state_dict)
    joint = [Action.INDEX_TO_ACTION[int(i)] for i in action_pair]
    new_state, info = mdp.get_state_transition(state, joint)
    return new_state.to_dict(), float(sum(info["sparse_reward_by_agent"]))


@pytest.fixture(scope="module")
def games_by_split():
    return {split: hd.load_games(split) for split in hd.SPLITS}


# ------------------------------------------------------------------------------------------
# safe loading
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("split", hd.SPLITS)
def test_safe_unpickler_equals_read_pickle(split):
    path = hd.human_data_path(split)
    assert path.name == f"clean_{split}_trials.pickle" and path.is_file()
    ours = hd.load_frame(split)
    pd.testing.assert_frame_equal(ours, pd.read_pickle(path))
    assert hd.load_frame(split) is ours  # cached per split


class _Evil:
    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return (self.func, self.args)


def test_refuses_malicious_pickles(tmp_path):
    import os

    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pickle"
    evil.write_bytes(pickle.dumps(_Evil(os.system, f"touch {marker}")))
    with pytest.raises(hd.UnsafePickleError, match="refusing pickle global"):
        hd.safe_load_pickle(evil)
    assert not marker.exists()
    assert issubclass(hd.UnsafePickleError, ConcordError)

    # builtins outside the allow-list, file machinery inside pandas/numpy, dotted attribute walks
    for func, *args in (
        (eval, "1+1"),
        (getattr, 1, "real"),
        (pd.read_pickle, str(evil)),
        (pd.read_csv, str(evil)),
        (pd.HDFStore, str(marker), "w"),
        (pd.eval, "1+1"),
        (pd.set_option, "display.width", 1),
        (np.load, str(evil)),
        (np.savetxt, str(marker), np.zeros(1)),
        (np.memmap, str(marker), "uint8", "w+", 0, (1,)),
    ):
        with pytest.raises(hd.UnsafePickleError):
            hd.safe_load_pickle(pickle.dumps(_Evil(func, *args)))
    for raw in (
        b"\x80\x04\x8c\x06pandas\x94\x8c\x0eio.pickle.read\x94\x93\x94.",  # dotted name
        b"\x80\x04\x8c\x06pandas\x94\x8c\x02io\x94\x93\x94.",  # a module
        b"\x80\x04\x8c\x11pandas.core.frame\x94\x8c\x0c__builtins__\x94\x93\x94.",
    ):
        with pytest.raises(hd.UnsafePickleError):
            hd.safe_load_pickle(raw)
    assert not marker.exists()

    # ordinary pandas/numpy data still loads, with every protocol
    df = pd.DataFrame(
        {
            "int": [1, 2],
            "str": pd.Series(["x", "y"], dtype=object),
            "when": pd.to_datetime(["2019-05-14", "2019-05-15"]).tz_localize("UTC"),
            "cat": pd.Categorical(pd.Index(["u", "v"], dtype=object)),
            "nullable": pd.array([1, None], dtype="Int64"),
            "delta": pd.to_timedelta([1, 2], unit="s"),
            "period": pd.period_range("2019-01", periods=2, freq="M"),
            "missing": [pd.NA, pd.NaT],
            "f32": np.array([1.5, np.nan], dtype=np.float32),
            # strings as object and python-backed arrays throughout: with pyarrow installed (the
            # cluster extra) pandas 3 backs inferred strings by pyarrow arrays, which no pickle of
            # the 2019 data holds and the loader rightly refuses
            "string": pd.array(["p", None], dtype=pd.StringDtype("python")),
            "objects": [np.int64(3), {"x": (1, 2)}],
            "sparse": pd.arrays.SparseArray([0, 1]),
        },
        index=pd.MultiIndex.from_arrays([[1, 2], pd.Index(["a", "b"], dtype=object)]),
    )
    df.columns = pd.Index(list(df.columns), dtype=object)
    for protocol in (2, 4, 5):
        pd.testing.assert_frame_equal(hd.safe_load_pickle(pickle.dumps(df, protocol=protocol)), df)
        arr = np.arange(6.0).reshape(2, 3)
        np.testing.assert_array_equal(hd.safe_load_pickle(pickle.dumps(arr, protocol=protocol)), arr)


def test_missing_package_and_bad_arguments(monkeypatch):
    with pytest.raises(ConcordError, match="train, test"):
        hd.human_data_path("validation")
    with pytest.raises(ConcordError, match="cramped_room"):
        hd.load_games("test", layouts=["random0"])  # the data's name, not ours

    real = importlib.util.find_spec

    def fake_find_spec(name, *args, **kwargs):
        return None if name == "overcooked_ai_py" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", fake_find_spec)
    with pytest.raises(ConcordError, match=r"pip install 'concordctl\[test\]'"):
        hd.human_data_path("train")


# ------------------------------------------------------------------------------------------
# conversion units
# ------------------------------------------------------------------------------------------


def test_action_index():
    assert [hd.action_index(a) for a in ([0, -1], [0, 1], [1, 0], [-1, 0], [0, 0])] == [0, 1, 2, 3, 4]
    assert hd.action_index("INTERACT") == hd.action_index("interact") == 5
    assert hd.action_index((1, 0)) == 2
    for bad in ("jump", [1, 1], [2, 0], None):
        with pytest.raises(ConcordError):
            hd.action_index(bad)
    assert [hd.action_index(a) for a in Action.INDEX_TO_ACTION] == list(range(6))


def test_convert_legacy_state_fields():
    legacy = {
        "players": [
            {"position": [3, 1], "orientation": [0, -1]},  # held_object missing = nothing held
            {"position": [1, 2], "orientation": [-1, 0],
             "held_object": {"name": "soup", "position": [1, 2], "state": ["onion", 3, 87]}},
        ],
        "objects": {
            "2,0": {"name": "soup", "position": [2, 0], "state": ["onion", 2, 0]},
            "4,1": {"name": "onion", "position": [4, 1]},
            "0,1": {"name": "soup", "position": [0, 1], "state": ["onion", 3, 7]},
        },
        "order_list": ["onion"],
        "pot_explosion": False,
    }
    d = hd.convert_legacy_state(legacy, timestep=5)
    assert d["timestep"] == 5 and d["bonus_orders"] == []
    assert d["all_orders"] == [{"ingredients": ("onion", "onion", "onion")}]
    p0, p1 = d["players"]
    assert p0 == {"position": (3, 1), "orientation": (0, -1), "held_object": None}
    held = p1["held_object"]
    assert held["cooking_tick"] == held["_cooking_tick"] == 20 and held["is_ready"]
    assert held["cook_time"] == 20 and not held["is_cooking"] and not held["is_idle"]
    assert held["position"] == (1, 2) and len(held["_ingredients"]) == 3
    assert [o["position"] for o in d["objects"]] == [(0, 1), (2, 0), (4, 1)]  # sorted
    cooking, idle, onion = d["objects"]
    assert cooking["cooking_tick"] == 7 and cooking["is_cooking"] and cooking["cook_time"] == 20
    assert idle["cooking_tick"] == -1 and idle["is_idle"] and idle["cook_time"] == -1
    assert idle["_ingredients"] == [{"name": "onion", "position": (2, 0)}] * 2
    assert onion == {"name": "onion", "position": (4, 1)}
    assert hd.convert_legacy_state(repr(legacy), timestep=5) == d  # the stored string form

    # the cap is a parameter
    d10 = hd.convert_legacy_state(legacy, cook_time_cap=10)
    assert d10["players"][1]["held_object"]["cooking_tick"] == 10
    assert d10["objects"][0]["cooking_tick"] == 7 and d10["objects"][0]["cook_time"] == 10

    # the reference reads it back, and agrees with its own legacy soup branch
    ref_mdp("cramped_room")
    assert OvercookedState.from_dict(d).to_dict() == d
    ref_held = mdp_mod.SoupState.from_dict(legacy["players"][1]["held_object"])
    assert hd.canonical_state({"players": [{**p1, "held_object": ref_held.to_dict()}], "objects": []}) == \
        hd.canonical_state({"players": [p1], "objects": []})

    # canonical form ignores timestep, orders and object order
    shuffled = dict(d, objects=list(reversed(d["objects"])), timestep=99, all_orders=[])
    assert hd.canonical_state(shuffled) == hd.canonical_state(d)
    assert hd.describe_difference(d, shuffled) is None
    moved = dict(d, players=[dict(p0, position=(2, 1)), p1])
    assert "players[0].position" in hd.describe_difference(d, moved)


# ------------------------------------------------------------------------------------------
# structure of the data
# ------------------------------------------------------------------------------------------


def test_structure(games_by_split):
    for split, games in games_by_split.items():
        frame = hd.load_frame(split)
        assert sum(len(g) for g in games) == len(frame)
        assert {g.layout for g in games} == set(hd.HUMAN_LAYOUTS)
        workers = {layout: {g.worker for g in games if g.layout == layout} for layout in hd.HUMAN_LAYOUTS}
        assert all(len(w) >= 6 for w in workers.values()), workers
        keys = Counter((g.run, g.worker, g.layout) for g in games)
        assert max(keys.values()) == 1  # one contiguous block per (run, worker, layout)
        for g in games:
            T = len(g)
            assert 1000 < T <= 1204
            assert g.split == split and hd.HUMAN_LAYOUTS[g.layout] == g.data_layout_name
            assert g.actions.shape == (T, 2) and g.actions.dtype == np.int64
            assert g.actions.min() >= 0 and g.actions.max() <= 5
            assert g.rewards.shape == g.score.shape == (T,)
            assert len(g.states) == len(g.next_states) == T
            assert set(np.unique(g.rewards)) <= {0.0, 5.0, 10.0}
            assert np.array_equal(g.score, np.cumsum(g.rewards))  # the score after the step
            assert [s["timestep"] for s in (g.states[0], g.states[-1], g.next_states[-1])] == [0, T - 1, T]
            # consecutive rows of one game: each recorded state is the previous next_state
            assert all(g.next_states[t] == g.states[t + 1] for t in range(T - 1))
            rows = frame[(frame["run"] == g.run) & (frame["workerid_num"] == g.worker)
                         & (frame["layout_name"] == g.data_layout_name)]
            assert len(rows) == T
            assert np.array_equal(rows["cur_gameloop"].to_numpy(), np.arange(T))
            assert np.array_equal(np.diff(rows.index.to_numpy()), np.ones(T - 1))


def test_round_trip_through_reference(games_by_split):
    rng = np.random.default_rng(0)
    for split, games in games_by_split.items():
        for layout in hd.HUMAN_LAYOUTS:
            ref_mdp(layout)
            states = [s for g in games if g.layout == layout for s in (g.states + g.next_states[-1:])]
            for i in rng.choice(len(states), size=200, replace=False):
                assert OvercookedState.from_dict(states[i]).to_dict() == states[i]


def _sample_transitions(games, layout, rng, n=300):
    """n transitions of a layout: every delivery (up to 100), 100 with soups/held objects, the rest
    uniformly at random."""
    pool = [(g, t) for g in games if g.layout == layout for t in range(len(g))]
    delivery = [i for i, (g, t) in enumerate(pool) if g.rewards[t] > 0]
    busy = [i for i, (g, t) in enumerate(pool)
            if any(p["held_object"] for p in g.states[t]["players"])
            and any(o["name"] == "soup" and not o["is_idle"] for o in g.states[t]["objects"])]
    chosen = set(rng.choice(delivery, size=min(100, len(delivery)), replace=False).tolist())
    chosen |= set(rng.choice(busy, size=100, replace=False).tolist())
    rest = [i for i in range(len(pool)) if i not in chosen]
    chosen |= set(rng.choice(rest, size=n - len(chosen), replace=False).tolist())
    return [pool[i] for i in sorted(chosen)]


def test_reference_reproduces_sample(games_by_split):
    games = games_by_split["test"]
    rng = np.random.default_rng(2019)
    for layout in hd.HUMAN_LAYOUTS:
        mdp = ref_mdp(layout)
        grid = next(g.grid for g in games if g.layout == layout)
        assert all(g.grid == grid for g in games if g.layout == layout)
        terrain = [row.replace("1", " ").replace("2", " ") for row in grid]
        assert terrain == ["".join(row) for row in mdp.terrain_mtx]
        sample = _sample_transitions(games, layout, rng)
        assert len(sample) == 300 and sum(g.rewards[t] > 0 for g, t in sample) >= 50
        for g, t in sample:
            got, sparse = ref_step(mdp, g.states[t], g.actions[t])
            where = f"{layout} worker {g.worker} {g.run} row {t}"
            assert hd.describe_difference(g.next_states[t], got) is None, where
            assert sparse == g.rewards[t] * hd.REWARD_FACTOR, where


# ------------------------------------------------------------------------------------------
# replay() with a stand-in env built on the reference
# ------------------------------------------------------------------------------------------


class RefVecEnv:
    """The engine contract implemented with the reference package (one state per env)."""

    def __init__(self, layout, num_envs, horizon=400, seed=0):
        self.layout, self.num_envs, self.horizon = layout, num_envs, horizon
        self.states = None

    def set_state_dicts(self, dicts):
        assert len(dicts) == self.num_envs
        self.mdp = ref_mdp(self.layout)
        self.states = [OvercookedState.from_dict(d) for d in dicts]

    def step(self, actions):
        assert actions.shape == (self.num_envs, 2)
        rewards = np.zeros(self.num_envs)
        for i, (s, a) in enumerate(zip(self.states, actions)):
            assert s.timestep + 1 < self.horizon
            self.states[i], info = self.mdp.get_state_transition(s, [Action.INDEX_TO_ACTION[j] for j in a])
            rewards[i] = sum(info["sparse_reward_by_agent"])
        return None, rewards, np.zeros(self.num_envs, dtype=bool), {}

    def get_state_dicts(self):
        return [s.to_dict() for s in self.states]


def test_replay_with_reference_env(games_by_split):
    games = games_by_split["test"]
    one_per_layout = [next(g for g in games if g.layout == layout) for layout in hd.HUMAN_LAYOUTS]
    made = []

    def make_env(layout, num_envs, horizon=400):
        made.append((layout, num_envs, horizon))
        return RefVecEnv(layout, num_envs, horizon)

    result = hd.replay(one_per_layout, make_env)
    assert set(result) == set(hd.HUMAN_LAYOUTS)
    for g in one_per_layout:
        r = result[g.layout]
        assert r == {"transitions": len(g), "states_matched": len(g), "rewards_matched": len(g),
                     "first_mismatch": None}
    assert [m[1] for m in made] == [len(g) for g in one_per_layout]
    assert all(h > len(g) for (_, _, h), g in zip(made, one_per_layout))

    class Broken(RefVecEnv):
        def get_state_dicts(self):
            out = super().get_state_dicts()
            out[3]["players"][1]["orientation"] = (0, 1) if out[3]["players"][1]["orientation"] != (0, 1) else (0, -1)
            return out

        def step(self, actions):
            obs, rew, done, info = super().step(actions)
            rew[7] += 20
            return obs, rew, done, info

    g = one_per_layout[0]
    r = hd.replay([g], lambda layout, num_envs, horizon=400: Broken(layout, num_envs, horizon))[g.layout]
    assert r["states_matched"] == len(g) - 1 and r["rewards_matched"] == len(g) - 1
    assert f"worker {g.worker} {g.run} row 3: players[1].orientation" in r["first_mismatch"]


# ------------------------------------------------------------------------------------------
# slow: every transition
# ------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_reference_reproduces_every_transition(games_by_split):
    report = {}
    for split, games in games_by_split.items():
        for layout in hd.HUMAN_LAYOUTS:
            mdp = ref_mdp(layout)
            n = states_ok = rewards_ok = 0
            first = None
            for g in games:
                if g.layout != layout:
                    continue
                for t in range(len(g)):
                    got, sparse = ref_step(mdp, g.states[t], g.actions[t])
                    diff = hd.describe_difference(g.next_states[t], got)
                    n += 1
                    states_ok += diff is None
                    rewards_ok += sparse == g.rewards[t] * hd.REWARD_FACTOR
                    if first is None and (diff or sparse != g.rewards[t] * hd.REWARD_FACTOR):
                        first = f"worker {g.worker} {g.run} row {t}: {diff or sparse}"
            report[(split, layout)] = (n, states_ok, rewards_ok, first)
    assert all(v[0] == v[1] == v[2] and v[0] > 7000 for v in report.values()), report


def test_engine_replays_every_transition(games_by_split):
    """The engine reproduces every recorded next state and reward (x4) of both splits (one
    batched step per layout and split, about 4 s each)."""
    from concordctl.envs.overcooked import OvercookedVecEnv

    def make_env(layout, num_envs, horizon):
        return OvercookedVecEnv(layout, num_envs=num_envs, horizon=horizon, obs=None)

    for split, games in games_by_split.items():
        result = hd.replay(games, make_env)
        assert set(result) == set(hd.HUMAN_LAYOUTS)
        assert all(v["transitions"] > 7000 for v in result.values())
        bad = {k: v for k, v in result.items()
               if not (v["transitions"] == v["states_matched"] == v["rewards_matched"])}
        assert not bad, (split, bad)


def test_humangame_is_a_dataclass():
    fields = [f.name for f in dataclasses.fields(hd.HumanGame)]
    assert fields == ["layout", "data_layout_name", "split", "worker", "run", "grid", "states",
                      "next_states", "actions", "rewards", "score"]
