"""PPO / MEP builders and the `zoo` commands that run them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from concordctl.errors import ConcordError
from concordctl.zoo import ppo
from concordctl.teammates.store import Zoo


def cli(*args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def test_training_is_deterministic_for_a_seed():
    cfg = ppo.PPOConfig(envs_per_member=4, rollout=20, total_steps=160, eval_every=1, eval_episodes=2, horizon=40,
                        alpha=0.01)
    a1, r1, _ = ppo.train_population("cramped_room", 2, cfg, seed=3)
    a2, r2, _ = ppo.train_population("cramped_room", 2, cfg, seed=3)
    for x, y in zip(a1, a2):
        for (k, v), (k2, w) in zip(x.state_dict().items(), y.state_dict().items()):
            assert k == k2 and np.array_equal(v.numpy(), w.numpy())
    assert [c.sparse_return for c in r1[0].checkpoints] == [c.sparse_return for c in r2[0].checkpoints]
    a3, _, _ = ppo.train_population("cramped_room", 2, cfg, seed=4)
    assert not np.array_equal(a1[0].head.weight.detach().numpy(), a3[0].head.weight.detach().numpy())


def test_the_compact_first_layer_learns_what_the_full_product_learns():
    """``compact_inputs`` (the default) changes only the order of float sums: after two updates the
    weights are those of the full first-layer product, to float precision."""
    kw = dict(envs_per_member=4, rollout=25, total_steps=200, eval_every=10, eval_episodes=1, horizon=50, alpha=0.01)
    fast, _, _ = ppo.train_population("cramped_room", 2, ppo.PPOConfig(**kw), seed=5)
    full, _, _ = ppo.train_population("cramped_room", 2, ppo.PPOConfig(**kw, compact_inputs=False), seed=5)
    for x, y in zip(fast, full):
        for (k, v), w in zip(x.state_dict().items(), y.state_dict().values()):
            assert torch.allclose(v, w, atol=1e-5), k


def test_zoo_bench_prints_both_rates_and_their_ratio():
    out = cli("zoo", "bench", "--layout", "cramped_room", "--updates", "1", "--repeats", "1", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["layout"] == "cramped_room" and res["env_steps_per_update"] == 6400
    assert res["env_steps_per_s"] > 0 and res["reference_env_steps_per_s"] > 0
    assert res["ratio"] == pytest.approx(res["env_steps_per_s"] / res["reference_env_steps_per_s"])
    bad = cli("zoo", "bench", "--layout", "kitchen_of_nowhere")
    assert bad.returncode != 0 and "kitchen_of_nowhere" in bad.stderr + bad.stdout


def test_mep_bonus_pushes_members_apart():
    """With the population-entropy bonus the members' action distributions differ more than the
    same population trained without it (same seed, same everything else)."""
    def spread(alpha):
        cfg = ppo.PPOConfig(envs_per_member=8, rollout=25, total_steps=2000, eval_every=100, eval_episodes=1,
                            horizon=50, alpha=alpha, entropy_coef=0.0)
        actors, _, _ = ppo.train_population("cramped_room", 3, cfg, seed=0)
        import torch

        obs = torch.rand(256, 5, 4, 26)
        with torch.no_grad():
            p = [torch.softmax(a(obs), -1) for a in actors]
        return float(sum((p[i] - p[j]).abs().sum(-1).mean() for i in range(3) for j in range(i + 1, 3)))

    assert spread(1.0) > spread(0.0)


def test_mep_bonus_of_a_rollout_is_minus_log_the_population_mean_probability():
    """The bonus computed after the rollout, in chunks, equals the formula of FACTS 2 applied to
    each sample on its own: -log of the mean over the members of the taken action's probability."""
    from concordctl.teammates.policies import MLPPolicy

    torch.manual_seed(0)
    actors = [MLPPolicy((5, 4, 26)) for _ in range(3)]
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 2, (7, 3, 5, 5, 4, 26)).astype(np.uint8)  # T=7 steps, M=3 members, n=5 samples
    acts = rng.integers(0, 6, (7, 3, 5))
    with torch.no_grad():
        probs = [[torch.softmax(a(torch.from_numpy(obs[:, m].reshape(35, -1).astype(np.float32))), -1).numpy()
                  for a in actors] for m in range(3)]  # [member whose samples][actor] -> [35, 6]
    own = np.stack([probs[m][m][np.arange(35), acts[:, m].reshape(-1)].reshape(7, 5) for m in range(3)], 1)
    got = ppo.mep_bonus(actors, obs, acts, own, chunk=4)
    for m in range(3):
        a = acts[:, m].reshape(-1)
        pbar = np.mean([probs[m][j][np.arange(35), a] for j in range(3)], axis=0)
        np.testing.assert_allclose(got[:, m].reshape(-1), -np.log(pbar), rtol=1e-5)
    assert got.min() > 0  # a probability below one: the bonus is positive


def test_checkpoint_choice_follows_facts():
    """init = step 0, final = last, mid = the checkpoint whose return is closest to half the final."""
    cps = [ppo.Checkpoint(s, {}, r, 0.0) for s, r in [(0, 0.0), (10, 20.0), (20, 55.0), (30, 90.0), (40, 100.0)]]
    picked = ppo.pick_checkpoints(cps)
    assert picked["init"].step == 0 and picked["final"].step == 40 and picked["mid"].step == 20


def test_bad_budget_is_one_clear_error():
    with pytest.raises(ConcordError, match="quick, default, paper"):
        ppo.budget_config("enormous")


def test_quick_build_final_beats_init(tmp_path):
    out = tmp_path / "cramped_room.h5"
    r = cli("zoo", "build", "--layout", "cramped_room", "--mep", "2", "--budget", "quick", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = cli("zoo", "list", "--zoo", str(out), "--json")
    assert r.returncode == 0, r.stderr
    rows = {row["id"]: row for row in json.loads(r.stdout)}
    assert len(rows) == 6
    for m in range(2):
        init, mid, final = (rows[f"cramped_room/mep-{m}/{t}"] for t in ("init", "mid", "final"))
        assert {init["kind"], final["kind"]} == {"mep"} and final["checkpoint"] == "final"
        assert final["self_play_return"] > init["self_play_return"]
    with Zoo(out) as z:
        rec = z.policy("cramped_room/mep-0/final")
        assert rec.provenance["training_steps"] > 0 and rec.provenance["alpha"] == 0.01
        assert set(rec.stats) >= {"sparse_return", "action_distribution", "training_eval"}
    # a second run finds everything built and changes nothing
    before = out.read_bytes()
    r = cli("zoo", "build", "--layout", "cramped_room", "--mep", "2", "--budget", "quick", "--out", str(out))
    assert r.returncode == 0 and "already built" in r.stdout
    assert out.read_bytes() == before


def test_killed_build_leaves_the_zoo_as_it_was(tmp_path):
    out = tmp_path / "z.h5"
    r = cli("zoo", "build", "--layout", "cramped_room", "--mep", "1", "--budget", "6400", "--out", str(out))
    assert r.returncode == 0, r.stderr
    before = out.read_bytes()
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "zoo", "build", "--layout", "cramped_room",
                             "--mep", "2", "--budget", "5000000", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(6)
    assert proc.poll() is None, "the long build ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert out.read_bytes() == before
    # nothing else but, maybe, the stage's training snapshot for a rerun to continue from and the
    # killed build's lock (taken when the build starts; a rerun takes it over, see the test below)
    assert set(p.name for p in tmp_path.iterdir()) <= {"z.h5", ".z.h5.mep2.resume.npz", "z.h5.lock"}
    with Zoo(out) as z:
        assert len(z.ids()) == 3


def test_import_human_then_list_show_rm(tmp_path):
    out = tmp_path / "cr.h5"
    r = cli("zoo", "import-human", "--layout", "random1", "--split", "test", "--zoo", str(out))
    assert r.returncode == 0, r.stderr
    rows = json.loads(cli("zoo", "list", "--zoo", str(out), "--json").stdout)
    assert [row["id"] for row in rows] == ["human/coordination_ring/test"]
    assert rows[0]["kind"] == "trajectories" and rows[0]["transitions"] == 9562  # the test split's size
    doc = json.loads(cli("zoo", "show", "human/coordination_ring/test", "--zoo", str(out), "--json").stdout)
    assert doc["arrays"]["actions"]["shape"] == [9562, 2] and doc["provenance"]["split"] == "test"
    with Zoo(out) as z:
        ts = z.trajectories("human/coordination_ring/test")
        first = json.loads(ts.arrays["states"][0])
        assert len(first["players"]) == 2 and set(ts.arrays["actions"].reshape(-1)) <= set(range(6))
    r = cli("zoo", "show", "nope", "--zoo", str(out))
    assert r.returncode == 2 and "no policy or trajectory set 'nope'" in r.stderr
    assert cli("zoo", "rm", "human/coordination_ring/test", "--zoo", str(out)).returncode == 0
    assert json.loads(cli("zoo", "list", "--zoo", str(out), "--json").stdout) == []
    r = cli("zoo", "build", "--layout", "random1", "--out", str(out))
    assert r.returncode == 2 and "nothing to build" in r.stderr


def _uniform_zoo(path, layouts=("cramped_room",), per_layout=3):
    from concordctl.teammates.policies import UniformPolicy
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    with ZooWriter(path) as w:
        for lay in layouts:
            for i in range(per_layout):
                net = UniformPolicy()
                w.put(PolicyRecord(f"{lay}/scripted-{i}/final", net.architecture(), "lossless", {},
                                   {"kind": "scripted", "layout": lay, "checkpoint": "final", "seed": i}))


def test_crossplay_writes_matrix_and_heatmap(tmp_path):
    zoo = tmp_path / "z.h5"
    _uniform_zoo(zoo, ("cramped_room", "coordination_ring"))
    out = tmp_path / "xp"
    r = cli("zoo", "crossplay", "--zoo", str(zoo), "--ids", "cramped_room/*", "--episodes", "2",
            "--out-dir", str(out), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["ids"] == [f"cramped_room/scripted-{i}/final" for i in range(3)]
    mean = np.array(doc["mean"])
    assert mean.shape == (3, 3) and (mean >= 0).all()
    rows = (out / "crossplay.csv").read_text().strip().splitlines()
    assert len(rows) == 4 and rows[0].split(",")[1:] == doc["ids"]
    assert np.allclose([[float(v) for v in row.split(",")[1:]] for row in rows[1:]], mean, atol=1e-3)
    assert (out / "crossplay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # members of two layouts cannot play together; a pattern that matches nothing is an error
    r = cli("zoo", "crossplay", "--zoo", str(zoo), "--out-dir", str(out))
    assert r.returncode == 2 and "one layout" in r.stderr
    r = cli("zoo", "crossplay", "--zoo", str(zoo), "--ids", "nope/*", "--out-dir", str(out))
    assert r.returncode == 2 and "matches no policy" in r.stderr


def test_diversity_separates_members_that_play_differently(tmp_path):
    from concordctl.teammates.policies import CategoricalPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    zoo = tmp_path / "z.h5"
    with ZooWriter(zoo) as w:
        for i, favourite in enumerate((0, 2, 4)):  # mostly north, mostly east, mostly stay
            logits = np.zeros(6)
            logits[favourite] = 2.0
            net = CategoricalPolicy(logits=logits)
            w.put(PolicyRecord(f"cramped_room/scripted-{i}/final", net.architecture(), "lossless", to_arrays(net),
                               {"kind": "scripted", "layout": "cramped_room", "checkpoint": "final", "seed": 0}))
    out = tmp_path / "div"
    r = cli("zoo", "diversity", "--zoo", str(zoo), "--episodes", "6", "--out-dir", str(out), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["points"] == 3 * 6 * 2
    assert doc["nearest_neighbour_same_member"] > 0.9  # three clearly different players, three clusters
    rows = (out / "diversity.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 36 and rows[0].startswith("id,episode,chef,x,y,p_north")
    assert (out / "diversity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_hsp_weights_selection_and_build(tmp_path):
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = ppo.sample_hidden_reward(rng)
        assert set(w) == set(ppo.HSP_WEIGHT_CHOICES)
        assert all(w[k] in v for k, v in ppo.HSP_WEIGHT_CHOICES.items())
    # greedy L1 selection on hand-made profiles: the two identical candidates are never both chosen
    profiles = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [0.0, 5.0]])
    chosen = ppo.select_diverse(profiles, 3)
    assert len(set(chosen)) == 3 and not {1, 2} <= set(chosen)
    out = tmp_path / "h.h5"
    r = cli("zoo", "build", "--layout", "cramped_room", "--hsp", "2", "--hsp-candidates", "3", "--budget", "12800",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    with Zoo(out) as z:
        assert z.ids() == sorted(f"cramped_room/hsp-{k}/{t}" for k in range(2) for t in ("init", "mid", "final"))
        rec = z.policy("cramped_room/hsp-0/final")
        assert rec.kind == "hsp" and set(rec.provenance["hidden_reward_weights"]) == set(ppo.HSP_WEIGHT_CHOICES)
        assert "event_profile_with_partner" in rec.stats and rec.provenance["candidates"] == 3
        picked = {z.policy(f"cramped_room/hsp-{k}/final").provenance["candidate"] for k in range(2)}
        assert len(picked) == 2


def test_hsp_biased_policy_follows_its_hidden_reward():
    """Two pairs, one biased policy paid +10 and one -10 per onion taken from a dispenser: after a
    short training the first takes clearly more onions (same seed for both)."""
    from concordctl.envs.overcooked.engine import HSP_EVENT_NAMES
    from concordctl.teammates.play import Team, play

    cfg = ppo.budget_config("40000", alpha=0.0)
    actors, _, _ = ppo.train_population("cramped_room", 0, cfg, seed=0, hidden_rewards=[
        {"pickup_onion_from_O": 10.0}, {"pickup_onion_from_O": -10.0}])
    team = Team(actors, ["lossless"] * 4)
    res = play("cramped_room", team, np.repeat([0, 2], 8), team, np.repeat([1, 3], 8), seed=1)
    onions = res.hsp_event_counts[:, 0, HSP_EVENT_NAMES.index("pickup_onion_from_O")]
    assert onions[:8].mean() > onions[8:].mean() + 2


def test_a_killed_build_keeps_the_stages_it_finished(tmp_path):
    """Stages land one by one: the scripted teammates (seconds) are in the file while the long MEP
    stage runs; killing it leaves a valid zoo holding them and no temporary files."""
    out = tmp_path / "z.h5"
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "zoo", "build", "--layout", "cramped_room",
                             "--scripted", "--mep", "2", "--budget", "5000000", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not out.exists() and time.time() < deadline:
            time.sleep(0.2)
        time.sleep(1)
        assert proc.poll() is None, "the long build ended before it could be killed"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with Zoo(out) as z:
        assert z.ids() == [f"cramped_room/script-{r}" for r in ("all", "dish", "onion")]
    # the build holds the zoo's lock from its start: the killed one leaves it, with its dead pid
    assert set(p.name for p in tmp_path.iterdir()) <= {"z.h5", "z.h5.lock", ".z.h5.mep2.resume.npz"}
    r = cli("zoo", "build", "--layout", "cramped_room", "--scripted", "--out", str(out))
    assert r.returncode == 0 and "already built" in r.stdout  # the stale lock was taken over
    assert not (tmp_path / "z.h5.lock").exists()


@pytest.mark.parametrize("hsp", [False, True])
def test_an_interrupted_population_resumes_from_its_snapshot_to_the_same_numbers(tmp_path, hsp):
    """Killed after its third update (the snapshot holds the second), a population continues from
    the snapshot to exactly the weights, checkpoints and curves of an uninterrupted run."""
    cfg = ppo.PPOConfig(envs_per_member=4, rollout=20, total_steps=80 * 6, eval_every=2, eval_episodes=2,
                        horizon=40, alpha=0.0 if hsp else 0.01)
    hidden = [{"pickup_onion_from_O": 10.0, "sparse": 1.0}] if hsp else None
    members = 0 if hsp else 2
    want_actors, want, _ = ppo.train_population("cramped_room", members, cfg, seed=5, hidden_rewards=hidden)
    snap = tmp_path / "pop.resume.npz"

    class Stop(Exception):
        pass

    calls = []

    def stop_after_three(done, total, info):
        calls.append(done)
        if len(calls) == 3:
            raise Stop

    with pytest.raises(Stop):
        ppo.train_population("cramped_room", members, cfg, seed=5, hidden_rewards=hidden, snapshot=snap,
                             progress=stop_after_three)
    assert snap.exists() and not list(tmp_path.glob("*.tmp"))
    resumed_at = []
    got_actors, got, _ = ppo.train_population("cramped_room", members, cfg, seed=5, hidden_rewards=hidden,
                                              snapshot=snap, progress=lambda d, t, i: resumed_at.append(d))
    assert resumed_at[0] == 3 * 80  # continued with the third update, the one the kill cut off
    for a, b in zip(want_actors, got_actors):
        for (k, v), (k2, w) in zip(a.state_dict().items(), b.state_dict().items()):
            assert k == k2 and torch.equal(v, w)
    for r, s in zip(want, got):
        assert [(c.step, c.sparse_return, c.sparse_std) for c in r.checkpoints] == \
            [(c.step, c.sparse_return, c.sparse_std) for c in s.checkpoints]
        for c, d in zip(r.checkpoints, s.checkpoints):
            assert all(np.array_equal(c.params[k], d.params[k]) for k in c.params)
        assert r.curve == s.curve
    # a snapshot of other settings is not used
    other = ppo.PPOConfig(**{**cfg.to_dict(), "hidden": tuple(cfg.hidden), "lr": cfg.lr / 2})
    seen = []
    ppo.train_population("cramped_room", members, other, seed=5, hidden_rewards=hidden, snapshot=snap,
                         progress=lambda d, t, i: seen.append(d))
    assert seen[0] == 80


def test_a_killed_build_continues_from_its_snapshot(tmp_path):
    """A build killed after its first snapshot is rerun: it says it continues, stores the population,
    removes the snapshot, and the zoo equals that of a build never interrupted."""
    args = ["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--budget", "64000"]
    ref = tmp_path / "ref.h5"
    assert cli(*args, "--out", str(ref)).returncode == 0
    out = tmp_path / "z.h5"
    snap = tmp_path / ".z.h5.mep2.resume.npz"
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not snap.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the build ended before it could be killed"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not out.exists() and snap.exists()
    r = cli(*args, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "continuing from the snapshot" in r.stdout and not snap.exists()
    with Zoo(ref) as a, Zoo(out) as b:
        assert a.ids() == b.ids()
        for i in a.ids():
            pa, pb = a.policy(i), b.policy(i)
            assert pa.stats == pb.stats and pa.provenance == pb.provenance
            assert all(np.array_equal(pa.params[k], pb.params[k]) for k in pa.params)


def test_mep_and_hsp_in_two_processes_give_the_zoo_of_one(tmp_path):
    """--jobs 2 trains the HSP stage in a second process while MEP trains: the zoo is the one a
    build of one process writes (same ids, stats, provenance and weights), and no snapshot is left."""
    args = ["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--hsp", "1", "--hsp-candidates", "2",
            "--budget", "12800"]
    one, two = tmp_path / "one.h5", tmp_path / "two.h5"
    r1 = cli(*args, "--jobs", "1", "--out", str(one))
    assert r1.returncode == 0, r1.stderr
    r2 = cli(*args, "--jobs", "2", "--out", str(two))
    assert r2.returncode == 0, r2.stderr
    out2 = r2.stdout + r2.stderr  # the stage summaries print through the progress display (stderr)
    assert "MEP:" in out2 and "HSP:" in out2
    with Zoo(one) as a, Zoo(two) as b:
        assert a.ids() == b.ids() and len(a.ids()) == 9
        for i in a.ids():
            pa, pb = a.policy(i), b.policy(i)
            assert pa.stats == pb.stats and pa.provenance == pb.provenance
            assert all(np.array_equal(pa.params[k], pb.params[k]) for k in pa.params)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.h5", "two.h5"]


def test_a_stage_that_fails_in_its_worker_process_is_one_clear_error():
    from concordctl.zoo.jobs import StageProcess

    worker = StageProcess("HSP", "concordctl.zoo.ppo:hsp_records",
                          {"layout": "cramped_room", "keep": 1, "budget": "enormous"}, threads=1)
    worker.poll()  # never raises
    with pytest.raises(ConcordError, match=r"HSP stage failed in its worker process: ConcordError: --budget "
                                           r"'enormous': allowed values are quick, default, paper"):
        worker.result()
    assert not worker.proc.is_alive()
