"""Behaviour-cloned proxies of the 2019 human players (concordctl.zoo.bc).

Needs the human data (overcooked-ai 1.1.0 sdist) and pandas; skips without them. The fast tests
train on slices of coordination_ring; one builds the quick proxy set of coordination_ring.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
import torch

pytest.importorskip("pandas")
if importlib.util.find_spec("overcooked_ai_py") is None:  # pragma: no cover
    pytest.skip("overcooked-ai (the human data) is not installed", allow_module_level=True)

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked import human_data as hd
from concordctl.errors import ConcordError
from concordctl.zoo import bc
from concordctl.teammates.policies import MLPPolicy, to_arrays

LAYOUT = "coordination_ring"


@pytest.fixture(scope="module")
def train_games():
    return hd.load_games("train", LAYOUT)


@pytest.fixture(scope="module")
def test_games():
    return hd.load_games("test", LAYOUT)


@pytest.fixture(scope="module")
def train_data(train_games):
    return bc.human_dataset(LAYOUT, "train", games=train_games)


@pytest.fixture(scope="module")
def quick_records():
    return bc.build_bc_proxies(LAYOUT, "quick", seed=0, pair_episodes=8, groups=2)


# ------------------------------------------------------------------------------------------
# dataset
# ------------------------------------------------------------------------------------------


def test_dataset_shapes_and_order(train_data, train_games):
    d = train_data
    n = 2 * sum(len(g) for g in train_games)
    assert len(d) == n
    assert d.obs.shape == (n, 5, 5, 26) and d.obs.dtype == np.uint8
    for name in ("actions", "worker", "seat", "game", "timestep"):
        arr = getattr(d, name)
        assert arr.shape == (n,), name
        assert arr.dtype == np.int64, name
    assert set(np.unique(d.seat)) == {0, 1}
    assert d.actions.min() >= 0 and d.actions.max() <= 5
    assert sorted(np.unique(d.game)) == list(range(len(train_games)))
    assert d.workers == sorted({g.worker for g in train_games})
    # both seats of every timestep, in order, with the recorded actions
    np.testing.assert_array_equal(d.actions, np.concatenate([g.actions.reshape(-1) for g in train_games]))
    np.testing.assert_array_equal(d.worker, np.concatenate([np.full(2 * len(g), g.worker) for g in train_games]))
    assert [tuple(x) for x in d.games] == [(g.worker, g.run) for g in train_games]


@pytest.mark.parametrize("which", ["start", "middle", "last"])
def test_obs_are_the_engines_encoding_of_the_recorded_state(train_data, train_games, which):
    d = train_data
    g_ix = 1 if which != "last" else len(train_games) - 1
    game = train_games[g_ix]
    t = {"start": 0, "middle": len(game) // 2 + 3, "last": len(game) - 1}[which]
    env = OvercookedVecEnv(LAYOUT, num_envs=1, horizon=len(game), obs=None, auto_reset=False)
    env.set_state_dicts([game.states[t]])
    direct = env.encode("lossless")[0]  # [2, W, H, 26]
    for seat in (0, 1):
        row = np.flatnonzero((d.game == g_ix) & (d.timestep == t) & (d.seat == seat))
        assert row.size == 1
        np.testing.assert_array_equal(d.obs[row[0]], direct[seat])
        assert d.actions[row[0]] == game.actions[t, seat]
    # the observing chef's position layer is its own: seat 0 and seat 1 views differ
    assert not np.array_equal(direct[0], direct[1])
    # the "episode ends soon" channel marks only the game's last steps
    assert direct[..., 25].any() == (which == "last")


def test_dataset_rejects_bad_layout_and_split():
    with pytest.raises(ConcordError, match="coordination_ring"):
        bc.human_dataset("many_orders", "train")
    with pytest.raises(ConcordError, match="split"):
        bc.human_dataset(LAYOUT, "validation")


# ------------------------------------------------------------------------------------------
# training and evaluation
# ------------------------------------------------------------------------------------------


def test_majority_baseline_by_hand():
    train = np.array([4, 4, 4, 0, 5])
    test = np.array([4, 0, 1])
    b = bc.majority_baseline(train, test)
    assert b["action"] == 4
    assert b["accuracy"] == pytest.approx(1 / 3)
    # p = [0.2, 0, 0, 0, 0.6, 0.2]; action 1 never seen in train -> the floor, not log(0)
    want = -(math.log(0.6) + math.log(0.2) + math.log(1e-8)) / 3
    assert b["cross_entropy"] == pytest.approx(want)
    assert math.isfinite(b["cross_entropy"])


def _hand_dataset(seqs: dict[tuple[int, int], list[int]]) -> bc.HumanDataset:
    """A dataset of the given action sequences per (game, seat), interleaved by timestep as the
    real ones are; observations are dummies."""
    rows = sorted((g, t, s, a) for (g, s), acts in seqs.items() for t, a in enumerate(acts))
    g, t, s, a = (np.array(c, dtype=np.int64) for c in zip(*rows))
    n = len(rows)
    return bc.HumanDataset("hand", "hand", np.zeros((n, 1, 1, 1), np.uint8), a, g, s, g, t,
                           [(int(x), "run") for x in sorted(set(g.tolist()))])


def test_history_baseline_by_hand():
    # chef 0 plays 0, 0, 4 over and over; chef 1 always 5 (so histories mixing the seats break)
    train = _hand_dataset({(0, 0): [0, 0, 4] * 4, (0, 1): [5] * 12})
    test = _hand_dataset({(0, 0): [0, 0, 4] * 2, (1, 0): [0, 0, 4], (1, 1): [5, 5, 5]})
    # one step back: after a 0 comes 0 or 4 equally often (the tie goes to 0), so chef 0's every
    # third step is missed (3 of 9); a game's first step (history -1) was followed by 0 and by 5
    # once each, so chef 1's first step is missed too, its others predicted
    one = bc.history_baseline(train, test, 1)
    assert one["n"] == 12
    assert one["accuracy"] == pytest.approx(8 / 12)
    # two steps back tell chef 0's pattern exactly, in the new game too; chef 1's first step of a
    # game (history -1, -1: followed by 0 and by 5 once each) is still missed
    two = bc.history_baseline(train, test, 2)
    assert two["accuracy"] == pytest.approx(11 / 12)
    with pytest.raises(ConcordError, match="at least 1"):
        bc.history_baseline(train, test, 0)


def test_evaluate_by_hand():
    net = MLPPolicy((1, 1, 2), (3,))
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.head.bias.copy_(torch.tensor([0.0, 0, 0, 0, math.log(5.0), 0]))  # p(stay) = 0.5
    obs = np.zeros((4, 1, 1, 2), dtype=np.uint8)
    ev = bc.evaluate(net, obs, np.array([4, 4, 0, 5]))
    assert ev["n"] == 4
    assert ev["accuracy"] == pytest.approx(0.5)
    assert ev["cross_entropy"] == pytest.approx((2 * math.log(2) + 2 * math.log(10)) / 4, rel=1e-5)


def test_fine_tuning_starts_from_the_given_network(train_games):
    """train_bc(init=...) starts from a copy of that network; its validation loss is the one to
    beat, so with no epochs (or nothing better) the copy comes back unchanged; val_mask names the
    held-out samples."""
    tr = bc.human_dataset(LAYOUT, "train", games=train_games[:2])
    start, _ = bc.train_bc(tr.obs, tr.actions, epochs=2, hidden=(32, 32), seed=0)
    before = {k: v.clone() for k, v in start.state_dict().items()}
    same, hist = bc.train_bc(tr.obs, tr.actions, epochs=0, hidden=(32, 32), seed=1, init=start)
    assert hist["best_epoch"] == 0 and hist["steps"] == 0
    for k, v in same.state_dict().items():
        assert torch.equal(v, before[k])
    assert same is not start
    mask = np.zeros(len(tr), dtype=bool)
    mask[:300] = True
    tuned, hist = bc.train_bc(tr.obs, tr.actions, epochs=2, hidden=(32, 32), seed=1, init=start, val_mask=mask)
    assert hist["val_samples"] == 300 and hist["train_samples"] == len(tr) - 300
    for k, v in start.state_dict().items():  # the start is left as it was
        assert torch.equal(v, before[k])
    if hist["best_epoch"] > 0:
        assert any(not torch.equal(v, before[k]) for k, v in tuned.state_dict().items())
    with pytest.raises(ConcordError, match="same architecture"):
        bc.train_bc(tr.obs, tr.actions, epochs=1, hidden=(16, 16), init=start)
    with pytest.raises(ConcordError, match="val_mask"):
        bc.train_bc(tr.obs, tr.actions, epochs=1, hidden=(32, 32), val_mask=mask[:10])


def test_fine_tuned_group_proxies_validate_on_what_the_pooled_proxy_held_out(quick_records, train_data):
    cfg = bc.BUDGETS["quick"]
    pooled_val = bc._validation_mask(len(train_data), cfg["val_fraction"], 0, bc.chunk_groups(train_data, cfg["chunk"]))
    tuned = [r for r in quick_records if r.id.split("/")[1].startswith("bc-gp")]
    assert len(tuned) == 2
    for rec in tuned:
        held = np.isin(train_data.worker, rec.provenance["data"]["workers"]) & pooled_val
        assert held.any()
        assert rec.provenance["training"]["validation"] == "the group's samples the pooled proxy held out"
        assert rec.provenance["training"]["val_samples"] == int(held.sum())


def test_bc_on_a_slice_beats_the_majority_baseline(train_games, test_games):
    """Three train games (both seats, ~7k samples) -> scored on three test games of other workers."""
    tr = bc.human_dataset(LAYOUT, "train", games=train_games[:3])
    te = bc.human_dataset(LAYOUT, "test", games=test_games[:3])
    net, hist = bc.train_bc(tr.obs, tr.actions, epochs=25, hidden=(128, 128), seed=0,
                            groups=bc.chunk_groups(tr, 50), patience=5)
    ev = bc.evaluate(net, te.obs, te.actions)
    base = bc.majority_baseline(tr.actions, te.actions)
    assert ev["n"] == len(te)
    # measured on this slice (seeds 0-2): CE 1.18-1.19 vs 1.49 for the majority baseline; greedy
    # accuracy 0.47-0.50 vs 0.51. About half the human actions are STAY, and when a human pauses is
    # not predictable from the state, so greedy accuracy hardly separates a good net from "always
    # STAY" (on other slices it is 0.49 vs 0.49, 0.45 vs 0.42): it only gets a sanity bound here.
    assert ev["cross_entropy"] < base["cross_entropy"] - 0.15
    assert ev["accuracy"] > base["accuracy"] - 0.1
    # where the human moved or interacted, the net's best non-STAY action is far better than the
    # train split's commonest non-STAY action (measured 0.61-0.62 vs 0.22)
    moved = te.actions != 4
    with torch.no_grad():
        logits = net(torch.from_numpy(te.obs[moved].astype(np.float32)))
    logits[:, 4] = -torch.inf
    move_acc = float((logits.argmax(-1).numpy() == te.actions[moved]).mean())
    counts = np.bincount(tr.actions[tr.actions != 4], minlength=6)
    base_move_acc = float((te.actions[moved] == counts.argmax()).mean())
    assert move_acc > base_move_acc + 0.2
    assert 1 <= hist["best_epoch"] <= hist["epochs_run"] <= 25


def test_train_bc_is_deterministic_and_reports_progress(train_data):
    sl = slice(0, 3000)
    seen = []
    kw = {"epochs": 3, "hidden": (32, 32), "batch_size": 128, "seed": 7}
    net_a, hist_a = bc.train_bc(train_data.obs[sl], train_data.actions[sl], progress=lambda *a: seen.append(a), **kw)
    before = torch.random.get_rng_state()
    net_b, hist_b = bc.train_bc(train_data.obs[sl], train_data.actions[sl], **kw)
    assert torch.equal(before, torch.random.get_rng_state())  # the caller's torch stream is left alone
    wa, wb = to_arrays(net_a), to_arrays(net_b)
    assert wa.keys() == wb.keys()
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k])
    assert hist_a["train_loss"] == hist_b["train_loss"] and hist_a["val_loss"] == hist_b["val_loss"]
    assert [s[0] for s in seen] == [1, 2, 3]
    assert all(isinstance(s[1], float) and isinstance(s[2], float) for s in seen)
    assert hist_a["val_samples"] == 300 and hist_a["train_samples"] == 2700
    assert hist_a["steps_run"] == 3 * math.ceil(2700 / 128)
    net_c, _ = bc.train_bc(train_data.obs[sl], train_data.actions[sl], **{**kw, "seed": 8})
    assert not np.array_equal(to_arrays(net_c)["head.weight"], wa["head.weight"])


def test_train_bc_keeps_the_best_validation_weights(train_data):
    obs, actions = train_data.obs[:2000], train_data.actions[:2000]
    net, hist = bc.train_bc(obs, actions, epochs=8, hidden=(64,), lr=3e-2, seed=0)
    val = bc._validation_mask(len(actions), 0.1, 0, None)
    assert val.sum() == hist["val_samples"] == 200
    kept = bc.evaluate(net, obs[val], actions[val])["cross_entropy"]
    assert kept == pytest.approx(hist["best_val_loss"], rel=1e-5)
    assert hist["best_val_loss"] == pytest.approx(min(hist["val_loss"]), rel=1e-6)
    assert hist["best_epoch"] == int(np.argmin(hist["val_loss"])) + 1
    assert hist["steps"] == hist["best_epoch"] * math.ceil(1800 / 256)


def test_train_bc_rejects_bad_input(train_data):
    with pytest.raises(ConcordError):
        bc.train_bc(train_data.obs[:10], train_data.actions[:9], epochs=1)
    with pytest.raises(ConcordError):
        bc.train_bc(train_data.obs[:10], np.full(10, 6), epochs=1)


# ------------------------------------------------------------------------------------------
# proxies
# ------------------------------------------------------------------------------------------


def test_build_bc_proxies_quick(quick_records, train_games, test_games):
    workers = sorted({g.worker for g in train_games})
    ids = [r.id for r in quick_records]
    assert ids == ([f"{LAYOUT}/bc-w{w}/final" for w in workers] + [f"{LAYOUT}/bc-g{k}/final" for k in range(2)]
                   + [f"{LAYOUT}/bc-gp{k}/final" for k in range(2)]
                   + [f"{LAYOUT}/bc-pooled/final", f"{LAYOUT}/h-proxy/final"])
    n_test = 2 * sum(len(g) for g in test_games)
    for rec in quick_records[:-1]:
        rec.validate()
        assert rec.encoding == "lossless"
        assert rec.architecture["class"] == "mlp" and rec.architecture["obs_shape"] == [5, 5, 26]
        assert rec.architecture["hidden"] == list(bc.BUDGETS["quick"]["hidden"])
        p = rec.provenance
        assert p["kind"] == "bc" and p["layout"] == LAYOUT and p["seed"] == 0 and p["checkpoint"] == "final"
        assert p["budget"] == "quick"
        assert isinstance(p["training_steps"], int) and p["training_steps"] > 0
        assert p["data"]["source"] == "overcooked-ai 1.1.0 clean_train_trials"
        assert p["data"]["split"] == "train" and p["data"]["seats"] == "both"
        h = rec.stats["heldout"]
        assert h["split"] == "test" and h["samples"] == n_test
        for k in ("accuracy", "cross_entropy", "majority_accuracy", "majority_cross_entropy"):
            assert math.isfinite(h[k])
        assert rec.stats["sparse_return"]["episodes"] == 16
        assert set(rec.stats["action_distribution"]) == {"north", "south", "east", "west", "stay", "interact"}
    for rec in quick_records:  # Carroll's play-time rules, recorded
        assert rec.provenance["play"] == {"no_waits": True, "unstuck_after": 3}
        assert rec.stats["action_distribution"]["stay"] == 0.0
    pooled = quick_records[-2]
    assert pooled.stats["heldout"]["cross_entropy"] < pooled.stats["heldout"]["majority_cross_entropy"] - 0.2
    assert pooled.provenance["data"]["workers"] == workers
    assert pooled.provenance["data"]["samples"] == 2 * sum(len(g) for g in train_games)
    groups = bc.worker_groups(bc.human_dataset(LAYOUT, "train", games=train_games), 2)
    for i, rec in enumerate(quick_records[len(workers):len(workers) + 4]):  # the proxy sets of groups
        k = i % 2  # fresh bc-g0, bc-g1, then the fine-tuned bc-gp0, bc-gp1
        assert rec.provenance["data"]["workers"] == groups[k]
        assert rec.provenance["data"]["grouping"] == {"by": "stay_share", "groups": groups, "group": k}
        assert rec.provenance["data"]["samples"] == 2 * sum(len(g) for g in train_games if g.worker in groups[k])
        assert ("init" in rec.provenance["training"]) == (i >= 2)
        if i >= 2:
            assert rec.provenance["training"]["init"] == f"{LAYOUT}/bc-pooled/final"
    for rec, w, g in zip(quick_records, workers, train_games):
        assert rec.provenance["data"]["workers"] == [w]
        assert rec.provenance["data"]["samples"] == 2 * sum(len(x) for x in train_games if x.worker == w)
    # the pooled network plays as stored
    net = pooled.network()
    assert net(torch.zeros(2, 5, 5, 26)).shape == (2, 6)


def test_h_proxy_and_carroll_protocol(quick_records, train_games, test_games):
    pooled, hp = quick_records[-2:]
    p = hp.provenance
    assert p["data"]["split"] == "test" and p["data"]["source"] == "overcooked-ai 1.1.0 clean_test_trials"
    assert p["data"]["workers"] == sorted({g.worker for g in test_games})
    assert p["data"]["samples"] == 2 * sum(len(g) for g in test_games)
    h = hp.stats["heldout"]
    assert h["split"] == "train" and h["samples"] == 2 * sum(len(g) for g in train_games)
    proto = hp.stats["carroll_protocol"]
    assert proto["bc_train_heldout"] == pooled.stats["heldout"]
    ph = proto["bc_train_heldout"]
    n_moves = sum(int((g.actions != 4).sum()) for g in test_games)
    assert ph["samples_no_stay"] == n_moves
    assert ph["accuracy_no_stay"] > ph["majority_accuracy_no_stay"] + 0.2
    pairs = proto["pairs"]
    assert pairs["bc_train"] == pooled.id and pairs["h_proxy"] == hp.id
    for k in ("bc_train_first", "h_proxy_first", "h_proxy_self_play"):
        assert pairs[k]["episodes"] == 8 and pairs[k]["mean"] >= 0
    assert pairs["mean_of_orders"] == pytest.approx((pairs["bc_train_first"]["mean"] + pairs["h_proxy_first"]["mean"]) / 2)
    hh = proto["human_human"]["test"]
    assert hh["games"] == len(test_games)
    total = sum(float(g.rewards.sum()) * 4 * 400 / len(g) for g in test_games) / len(test_games)
    assert hh["per_horizon"] == pytest.approx(total)
    assert proto["carroll"] == bc.CARROLL[LAYOUT]
    assert set(proto["targets"]) == {"accuracy", "cross_entropy", "pair_return"}
    assert proto["targets"] == bc.targets_met(LAYOUT, ph, pairs)


def test_zoo_show_prints_the_protocol_beside_carrolls_numbers(quick_records, tmp_path):
    from typer.testing import CliRunner

    from concordctl.cli.main import app
    from concordctl.teammates.store import ZooWriter

    path = tmp_path / "z.h5"
    with ZooWriter(path) as w:
        w.put(quick_records[-1])
    r = CliRunner().invoke(app, ["zoo", "show", f"{LAYOUT}/h-proxy/final", "--zoo", str(path)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "Carroll et al. 2019's protocol" in r.output
    assert "0.477" in r.output and "1.393" in r.output and "64.5" in r.output  # theirs: accuracy, CE, pair mean
    pooled_acc = quick_records[-2].stats["heldout"]["accuracy"]
    assert f"{pooled_acc:.3f}" in r.output


def _tiny_record(train_data, name: str, rows: slice, rules) -> "bc.PolicyRecord":
    net, _ = bc.train_bc(train_data.obs[rows], train_data.actions[rows], epochs=1, hidden=(16,), seed=0)
    prov = {"kind": "bc", "layout": LAYOUT, "checkpoint": "final"}
    if rules is not None:
        prov["play"] = rules.to_dict()
    return bc.PolicyRecord(id=f"{LAYOUT}/{name}/final", architecture=net.architecture(), encoding="lossless",
                           params=to_arrays(net), provenance=prov)


def test_pair_returns_at_a_tiny_budget(train_data):
    from concordctl.teammates.play import CARROLL_RULES

    a = _tiny_record(train_data, "a", slice(0, 1000), CARROLL_RULES)
    b = _tiny_record(train_data, "b", slice(1000, 2000), CARROLL_RULES)
    res = bc.pair_returns(LAYOUT, a, b, episodes=3, seed=1, horizon=40)
    assert res == bc.pair_returns(LAYOUT, a, b, episodes=3, seed=1, horizon=40)  # deterministic
    assert res["horizon"] == 40 and res["bc_train"] == a.id and res["h_proxy"] == b.id
    for k in ("bc_train_first", "h_proxy_first", "h_proxy_self_play"):
        assert res[k]["episodes"] == 3 and math.isfinite(res[k]["mean"])
    with pytest.raises(ConcordError, match="episode"):
        bc.pair_returns(LAYOUT, a, b, episodes=0)


def test_worker_groups_are_deterministic_balanced_and_alike(train_data):
    d = train_data
    share = {w: float(np.mean(d.actions[d.worker == w] == 4)) for w in d.workers}
    for n in (4, 8):
        if n > len(d.workers):
            continue
        groups = bc.worker_groups(d, n)
        assert groups == bc.worker_groups(d, n)
        assert sorted(w for g in groups for w in g) == d.workers  # a partition of the workers
        sizes = [len(g) for g in groups]
        assert max(sizes) - min(sizes) <= 1 and sizes == sorted(sizes, reverse=True)
        for a, b in zip(groups, groups[1:]):  # alike workers together: groups ordered by share of STAY
            assert max(share[w] for w in a) <= min(share[w] for w in b)
    # the same games in another order give the same groups
    idx = np.random.default_rng(0).permutation(len(d))
    shuffled = bc.HumanDataset(d.layout, d.split, d.obs[idx], d.actions[idx], d.worker[idx], d.seat[idx],
                               d.game[idx], d.timestep[idx], d.games)
    assert bc.worker_groups(shuffled, 4) == bc.worker_groups(d, 4)
    with pytest.raises(ConcordError, match="allowed: 1 to"):
        bc.worker_groups(d, len(d.workers) + 1)


def _walk(path, seat_paths=None, worker=1):
    """A one-game HumanDataset of chefs at the given (x, y) cells of a 5x5 grid, timestep by
    timestep (channel 0, the acting chef's own position, is all rotation_share reads)."""
    seat_paths = seat_paths or [path]
    obs, seat, ts = [], [], []
    for t in range(len(seat_paths[0])):
        for s_, p in enumerate(seat_paths):
            o = np.zeros((5, 5, 26), dtype=np.uint8)
            o[p[t][0], p[t][1], 0] = 1
            obs.append(o)
            seat.append(s_)
            ts.append(t)
    n = len(obs)
    return bc.HumanDataset("coordination_ring", "train", np.stack(obs), np.zeros(n, dtype=np.int64),
                           np.full(n, worker, dtype=np.int64), np.array(seat), np.zeros(n, dtype=np.int64),
                           np.array(ts), [(worker, "r")])


def test_rotation_share_by_hand():
    ring = [(1, 1), (2, 1), (3, 1), (3, 2), (3, 3), (2, 3), (1, 3), (1, 2)] * 2  # once round, twice
    assert bc.rotation_share(_walk(ring), 1) == 1.0
    # the other seat going the other way round still keeps to one way: the share is per seat
    assert bc.rotation_share(_walk(ring, [ring, ring[::-1]]), 1) == 1.0
    back_and_forth = [(1, 1), (2, 1), (1, 1), (2, 1), (1, 1)]  # 4 moves: 2 one way, 2 the other
    assert bc.rotation_share(_walk(back_and_forth), 1) == 0.5
    three_one = [(1, 1), (2, 1), (3, 1), (3, 2), (3, 1)]  # 3 moves one way, then 1 back
    assert bc.rotation_share(_walk(three_one), 1) == 0.75
    assert bc.rotation_share(_walk([(1, 1)] * 4), 1) == 0.5  # no moves round


def test_rotation_groups_of_coordination_ring_are_the_measured_ones(train_data):
    """Grouped by rotation, coordination_ring's train workers come out as docs/zoo.md's rotation row
    (its groups were read off rotation.txt, computed from the recorded states, not the observations)."""
    d = train_data
    share = {w: bc.rotation_share(d, w) for w in d.workers}
    assert share[3] > 0.98 and share[18] < 0.51  # rotation.txt: 0.98/0.99 and 0.50/0.50
    groups = bc.worker_groups(d, 4, by="rotation")
    assert groups == [[12, 18], [14, 17], [1, 2], [3, 11]]
    for a, b_ in zip(groups, groups[1:]):
        assert max(share[w] for w in a) <= min(share[w] for w in b_)
    assert groups != bc.worker_groups(d, 4)  # not the STAY-share grouping
    with pytest.raises(ConcordError, match="allowed values are stay_share, rotation"):
        bc.worker_groups(d, 4, by="pace")


def test_build_bc_proxies_rejects_bad_layout_and_budget():
    with pytest.raises(ConcordError) as err:
        bc.build_bc_proxies("many_orders")
    for name in hd.HUMAN_LAYOUTS:
        assert name in str(err.value)
    with pytest.raises(ConcordError, match="quick"):
        bc.build_bc_proxies(LAYOUT, budget="huge")


def test_budgets():
    assert set(bc.BUDGETS) == {"quick", "default", "paper"}
    for cfg in bc.BUDGETS.values():
        assert cfg["epochs"] > 0 and len(cfg["hidden"]) >= 1


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["coordination_ring", "cramped_room"])
def test_default_pooled_pair_delivers(layout):
    (rec,) = bc.build_bc_proxies(layout, "default", seed=0, workers=False, h_proxy=False)
    assert rec.stats["sparse_return"]["mean"] > 0
    assert rec.stats["heldout"]["cross_entropy"] < rec.stats["heldout"]["majority_cross_entropy"] - 0.2
