"""The zoo build planner, cross-play / diversity and the quick start's plan as library functions,
called without the CLI (the commands' own tests are in test_zoo_build.py and test_quickstart.py)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from concordctl.errors import ConcordError
from concordctl.zoo import build as b
from concordctl.zoo.build import BuildRequest, build_zoo


@pytest.mark.parametrize("req, message", [
    (BuildRequest("cramped_room"), "nothing to build"),
    (BuildRequest("cramped_room", hsp=3, hsp_candidates=2), "--hsp-candidates 2 is fewer than --hsp 3"),
    (BuildRequest("cramped_room", mep=2, backend="slurm"), "--backend 'slurm': allowed values are local, ray"),
    (BuildRequest("cramped_room", mep=2, address="auto"), "--address auto: only with --backend ray"),
    (BuildRequest("cramped_room", mep=2, backend="ray", jobs=2), "--jobs 2: only with --backend local"),
    (BuildRequest("coordination_ring", bc_human=True, bc_groups=4, bc_groups_by="pace"),
     "--bc-groups-by 'pace': allowed values are stay_share, rotation"),
    (BuildRequest("coordination_ring", bc_human=True, bc_groups_by="rotation"),
     "--bc-groups-by rotation: only with --bc-human --bc-groups N"),
])
def test_a_bad_request_is_refused_before_any_file_is_touched(tmp_path, req, message):
    out = tmp_path / "z.h5"
    with pytest.raises(ConcordError, match=message):
        build_zoo(BuildRequest(**{**req.__dict__, "out": out}))
    assert list(tmp_path.iterdir()) == []


def test_ray_asked_without_ray_installed_is_one_clear_error(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    with pytest.raises(ConcordError, match=r"--backend ray needs Ray: pip install 'concordctl\[cluster\]'"):
        build_zoo(BuildRequest("cramped_room", mep=2, backend="ray", out=tmp_path / "z.h5"))
    assert list(tmp_path.iterdir()) == []


def test_the_plan_trains_what_is_missing_and_names_the_snapshots(tmp_path):
    zoo = tmp_path / "z.h5"
    req = BuildRequest("cramped_room", mep=2, hsp=2, budget="12800", seed=3)
    mep, hsp = b.plan_populations(req, "cramped_room", zoo, {})
    assert (mep.label, mep.snapshot, mep.target) == ("MEP", tmp_path / ".z.h5.mep2.resume.npz",
                                                    "concordctl.zoo.ppo:mep_records")
    assert mep.kwargs == {"layout": "cramped_room", "members": 2, "budget": "12800", "seed": 3, "alpha": 0.01}
    assert hsp.snapshot == tmp_path / ".z.h5.hsp4.resume.npz" and hsp.kwargs["candidates"] == 4  # 2 x --hsp
    # entries there with this budget and seed are kept; another seed, or --force, trains them again
    have = {f"cramped_room/mep-{m}/{t}": {"budget": "12800", "seed": 3} for m in range(2) for t in b.CHECKPOINT_TAGS}
    assert b.plan_populations(req, "cramped_room", zoo, have)[0] is None
    assert b.plan_populations(BuildRequest(**{**req.__dict__, "seed": 4}), "cramped_room", zoo, have)[0] is not None
    assert b.plan_populations(BuildRequest(**{**req.__dict__, "force": True}), "cramped_room", zoo, have)[0] is not None
    one = b.plan_populations(BuildRequest("cramped_room", mep=1), "cramped_room", zoo, {})[0]
    assert one.label == "SP" and one.snapshot.name == ".z.h5.sp1.resume.npz"
    assert b.plan_populations(BuildRequest("cramped_room", scripted=True), "cramped_room", zoo, {}) == (None, None)


def test_build_zoo_stores_the_scripted_stage_then_finds_it_built(tmp_path):
    out = tmp_path / "z.h5"
    events = []
    res = build_zoo(BuildRequest("cramped_room", scripted=True, out=out), events.append)
    assert res.path == out and res.already_built == []
    assert [r.id for r in res.records] == [f"cramped_room/script-{r}" for r in ("onion", "dish", "all")]
    assert events == [b.StageStarted("scripted", "scripted teammates on cramped_room: measuring"),
                      b.StageEnded("scripted")]
    from concordctl.teammates.store import Zoo

    with Zoo(out) as z:
        assert z.ids() == sorted(r.id for r in res.records)
    before = out.read_bytes()
    again = build_zoo(BuildRequest("cramped_room", scripted=True, out=out), events.append)
    assert again.records == [] and again.already_built == ["the scripted teammates (no budget: rule-based)"]
    assert out.read_bytes() == before and len(events) == 2  # nothing measured, nothing written


# ------------------------------------------------------------------------------- crossplay, diversity
def _zoo(path: Path, favourites=(0, 2, 4), layout="cramped_room") -> list[str]:
    from concordctl.teammates.policies import CategoricalPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    ids = []
    with ZooWriter(path) as w:
        for i, favourite in enumerate(favourites):
            logits = np.zeros(6)
            logits[favourite] = 2.0
            net = CategoricalPolicy(logits=logits)
            ids.append(f"{layout}/scripted-{i}/final")
            w.put(PolicyRecord(ids[-1], net.architecture(), "lossless", to_arrays(net),
                               {"kind": "scripted", "layout": layout, "checkpoint": "final", "seed": 0}))
    return ids


def test_crossplay_returns_are_the_pairs_games_and_repeat_for_a_seed(tmp_path):
    from concordctl.zoo import analysis
    from concordctl.teammates.play import play

    ids = _zoo(tmp_path / "z.h5")
    chosen, layout, team = analysis.load_members(tmp_path / "z.h5", None, "crossplay")
    assert chosen == ids and layout == "cramped_room"
    mean, std = analysis.crossplay_returns(layout, team, 3, 2, seed=5)
    assert mean.shape == std.shape == (3, 3) and (std >= 0).all()
    again, _ = analysis.crossplay_returns(layout, team, 3, 2, seed=5)
    np.testing.assert_array_equal(mean, again)
    # row i, column j: member i as chef 1 with member j as chef 2, two games, in the batch's order
    first = np.repeat(np.arange(3).repeat(3), 2)
    second = np.repeat(np.tile(np.arange(3), 3), 2)
    games = play(layout, team, first, team, second, seed=5).sparse_return.reshape(3, 3, 2)
    np.testing.assert_array_equal(mean, games.mean(-1))


def test_crossplay_writes_its_files_and_bounds_its_batch(tmp_path):
    from concordctl.zoo import analysis

    ids = _zoo(tmp_path / "z.h5")
    res = analysis.crossplay(tmp_path / "z.h5", "cramped_room/scripted-[01]/*", episodes=2, seed=0,
                             out_dir=tmp_path / "xp")
    assert res.ids == ids[:2] and res.csv == tmp_path / "xp" / "crossplay.csv"
    rows = res.csv.read_text().strip().splitlines()
    assert rows[0].split(",")[1:] == ids[:2]
    assert np.allclose([[float(v) for v in r.split(",")[1:]] for r in rows[1:]], res.mean, atol=1e-3)
    assert res.png.read_bytes()[:4] == b"\x89PNG"
    assert json.loads(json.dumps(res.to_json()))["mean"] == res.mean.tolist()
    with pytest.raises(ConcordError, match="is 18 games in one batch, more than 17"):
        analysis.crossplay(tmp_path / "z.h5", episodes=2, out_dir=tmp_path / "big", max_games=17)
    assert not (tmp_path / "big").exists()


def test_nearest_neighbour_share_counts_points_beside_their_own_member():
    from concordctl.zoo.analysis import nearest_neighbour_same

    xy = np.array([[0.0, 0.0], [0.0, 0.1], [5.0, 5.0], [5.0, 5.1]])
    assert nearest_neighbour_same(xy, np.array([0, 0, 1, 1])) == 1.0
    assert nearest_neighbour_same(xy, np.array([0, 1, 0, 1])) == 0.0
    assert nearest_neighbour_same(xy, np.array([0, 0, 0, 1])) == 0.5


def test_diversity_points_separate_players_that_differ(tmp_path):
    from concordctl.zoo import analysis

    ids = _zoo(tmp_path / "z.h5")
    _, layout, team = analysis.load_members(tmp_path / "z.h5", None, "diversity")
    res = analysis.diversity_points(layout, team, ids, episodes=6, seed=0)
    assert res.points == 3 * 6 * 2 and res.xy.shape == (36, 2)
    np.testing.assert_allclose(res.dist.sum(1), 1.0)
    assert list(res.who[:12]) == [0] * 12 and res.nearest_neighbour_same_member > 0.9
    # the member that mostly stays (logit of action 4) stays most in its points
    stay = [res.dist[res.who == m, 4].mean() for m in range(3)]
    assert int(np.argmax(stay)) == 2


# -------------------------------------------------------------------------------------- quick start
def test_the_quick_start_plan_reuses_resumes_and_retrains(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import concordctl.runs.run
    from concordctl.quickstart import needs_evaluation, plan_runs, train_args

    def config(algo, seed, **learner):
        return {"stream": {"name": "quickstart"}, "algo": algo, "seed": seed, "learner": {"threads": 1, **learner}}

    monkeypatch.setattr(concordctl.runs.run, "run_config", lambda spec, algo, seed, overrides: config(algo, seed))
    spec = SimpleNamespace(name="quickstart")
    res = tmp_path / "results"
    done, half, other = (res / f"quickstart__{a}__s0" for a in ("concord", "vanilla", "ewc"))
    for run, cfg in ((done, config("concord", 0)), (half, config("vanilla", 0)), (other, config("ewc", 1))):
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps(cfg))
    (done / "state.json").write_text(json.dumps({"complete": True}))
    plans = plan_runs(spec, ["concord", "vanilla", "ewc", "clear"], 1, force=False, results=res)
    assert [(p.algo, p.action, p.differs) for p in plans] == [
        ("concord", "reuse", ()), ("vanilla", "resume", ()), ("ewc", "force", ("seed",)), ("clear", "fresh", ())]
    assert [p.trains for p in plans] == [False, True, True, True]
    assert [train_args(p)[-1] for p in plans[1:]] == ["--resume", "--force", "1"]
    assert {p.action for p in plan_runs(spec, ["concord", "vanilla"], 2, force=True, results=res)} == {"force"}
    # a matrix is reused only when complete and at least as new as the run's state
    assert needs_evaluation(done, trained_now=False)  # none yet
    (done / "eval").mkdir()
    (done / "eval" / "matrix.json").write_text(json.dumps({"complete": True}))
    later = time.time() + 5
    os.utime(done / "eval" / "matrix.json", (later, later))
    assert not needs_evaluation(done, trained_now=False)
    assert needs_evaluation(done, trained_now=True)
    (done / "eval" / "matrix.json").write_text(json.dumps({"complete": False}))
    os.utime(done / "eval" / "matrix.json", (later, later))
    assert needs_evaluation(done, trained_now=False)


def test_the_cli_knows_the_groupings_the_bc_builder_does():
    from concordctl.zoo import bc

    assert b.BC_GROUPS_BY == bc.WORKER_GROUPINGS


def test_bc_proxies_are_rebuilt_when_missing_or_grouped_another_way():
    lay = "coordination_ring"
    req = BuildRequest(lay, bc_human=True, bc_groups=2, budget="default", seed=0)

    def prov(by="stay_share"):
        return {"budget": "default", "seed": 0, "data": {"grouping": {"by": by}}}

    have = {f"{lay}/{n}/final": {"budget": "default", "seed": 0} for n in ("bc-pooled", "h-proxy")}
    have.update({f"{lay}/{f}{k}/final": prov() for f in ("bc-g", "bc-gp") for k in range(2)})
    assert not b.bc_proxies_to_build(req, lay, have)
    assert b.bc_proxies_to_build(BuildRequest(**{**req.__dict__, "bc_groups": 3}), lay, have)  # bc-g2 missing
    assert b.bc_proxies_to_build(BuildRequest(**{**req.__dict__, "seed": 1}), lay, have)
    assert b.bc_proxies_to_build(BuildRequest(**{**req.__dict__, "bc_groups_by": "rotation"}), lay, have)
    have[f"{lay}/bc-gp1/final"] = prov("rotation")  # one grouped another way: the set is rebuilt
    assert b.bc_proxies_to_build(req, lay, have)
