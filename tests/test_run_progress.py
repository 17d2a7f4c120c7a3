"""What a training run tells its user and records: the exact budget, a plain line per teammate
without a terminal, the run's log, the recogniser's bounded cost, and evaluation in batches."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.evaluation import matrix
from concordctl.runs.run import budget_note, planned_task_steps, prepare_run, train
from concordctl.streams import load_stream
from concordctl.teammates.store import ZooWriter

from conftest import TINY_LEARNER as LEARNER  # noqa: E402  (the learners' settings for tiny test runs)


from conftest import fixed_policy as _policy  # noqa: E402


@pytest.fixture(scope="module")
def stream(tmp_path_factory) -> Path:
    """Three scripted teammates, horizon 20, 100 steps each (5 episodes: a batch of 4 and one of 1)."""
    d = tmp_path_factory.mktemp("progress")
    names = {"mover": [2.0, 2.0, 2.0, 2.0, -2.0, 0.0], "sitter": [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0],
             "worker": [0.0, 0.0, 0.0, 0.0, 0.0, 3.0]}
    with ZooWriter(d / "cramped_room.h5") as w:
        for name, logits in names.items():
            w.put(_policy(name, logits))
    spec = {"name": "tiny3", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
            "zoo": str(d / "cramped_room.h5"), "teammates": [f"cramped_room/{n}/final" for n in names],
            "steps_per_teammate": 100, "eval": {"test_episodes": 2, "recognition_episodes": 2}, "learner": LEARNER}
    (d / "tiny3.yaml").write_text(yaml.safe_dump(spec))
    return d / "tiny3.yaml"


def _curves(run: Path) -> list[dict]:
    return [json.loads(l) for l in (run / "curves.jsonl").read_text().splitlines()]


def test_the_asked_budget_is_trained_exactly_with_a_shorter_last_batch(stream, tmp_path):
    spec = load_stream(stream)
    assert planned_task_steps(spec) == 100 and budget_note(spec) is None
    run, cfg = prepare_run(spec, "vanilla", 0, {}, tmp_path / "r", False, False)
    state = train(run, cfg)
    assert [c["task_steps"] for c in _curves(run) if c["stage"] == 1] == [80, 100]  # 4 episodes, then 1
    assert state["total_steps"] == 300 and state["steps_per_teammate"] == 100
    metas = [json.loads((run / "checkpoints" / f"task-{t:02d}" / "meta.json").read_text()) for t in (1, 2, 3)]
    assert [m["task_steps"] for m in metas] == [100, 100, 100] and [m["total_steps"] for m in metas] == [100, 200, 300]


def test_a_budget_between_whole_episodes_is_said_and_rounded_up(stream):
    import dataclasses

    spec = dataclasses.replace(load_stream(stream), steps_per_teammate=90)
    assert planned_task_steps(spec) == 100
    assert "training 100 (5 episodes) per teammate" in budget_note(spec)


def test_without_a_terminal_one_line_per_teammate_and_a_log_beside_the_run(stream, tmp_path):
    run = tmp_path / "r"
    res = CliRunner().invoke(app, ["train", "--stream", str(stream), "--algo", "concord", "--out", str(run)])
    assert res.exit_code == 0, res.output
    lines = [l for l in res.stdout.splitlines() if l.startswith("teammate ")]
    assert [l.split(":")[0] for l in lines] == ["teammate 1/3 mover", "teammate 2/3 sitter", "teammate 3/3 worker"]
    assert all("100 steps, return" in l and "steps/s, elapsed" in l and "remaining" in l for l in lines)
    log = (run / "train.log").read_text()
    for k in (1, 2, 3):
        assert f"teammate {k}/3 (" in log and f"teammate {k}/3: trained 100 env steps" in log
        assert f"teammate {k}/3: the recogniser took" in log or f"teammate {k}/3 done" in log
        assert f"teammate {k}/3 done: 100 steps" in log
    assert "finished 3/3 teammates: 300 env steps in all" in log and "env steps/s" in log
    state = json.loads((run / "state.json").read_text())
    assert state["steps_per_s"] > 0
    assert {"rollout", "critic", "actor", "recogniser", "checkpoint", "total"} <= set(state["seconds"])
    # the machine the run trained on, in one line (CPU, cores, bfloat16, torch and its threads)
    from concordctl.runs.run import machine

    assert state["machines"] == [machine()] and " cores, " in machine() and "bfloat16, torch " in machine()


def test_the_recognisers_epochs_are_capped_and_it_stops_on_a_plateau(stream, tmp_path):
    spec = load_stream(stream)
    over = {"recogniser_train_episodes": 4, "recogniser_batch_episodes": 6, "recogniser_epochs": 40,
            "recogniser_patience": 2}
    run, cfg = prepare_run(spec, "concord", 0, over, tmp_path / "r", False, False)
    events = []
    train(run, cfg, progress=lambda r: events.append(r) if r.get("event") == "phase" else None)
    after = [json.loads((run / "checkpoints" / f"task-{t:02d}" / "meta.json").read_text())["after_task"]
             for t in (1, 2, 3)]
    # all 4 episodes of one teammate; then 3 of each of 2 teammates; then 2 of each of 3
    assert [a["recogniser_episodes_per_epoch"] for a in after] == [4, 6, 6]
    assert all(1 <= a["recogniser_epochs"] <= 40 for a in after)
    assert any(a["recogniser_epochs"] < 40 for a in after)  # patience 2 stops before 40 epochs
    phases = {e["phase"] for e in events}
    assert {"recogniser: training", "recogniser: playing its episodes", "writing the checkpoint"} <= phases
    # the same seed draws the same episodes: the same recogniser
    run2, cfg2 = prepare_run(spec, "concord", 0, over, tmp_path / "r2", False, False)
    train(run2, cfg2)
    a, b = (np.load(r / "checkpoints" / "task-03" / "weights.npz") for r in (run, run2))
    assert all(np.array_equal(a[k], b[k]) for k in a.files if k.startswith("recogniser."))


def test_groups_of_one_actor_play_as_the_actor_itself(stream):
    """A rollout whose envs are split among groups that hold the same actor is the plain rollout."""
    from concordctl.learners.vanilla import Vanilla
    from concordctl.learners.config import LearnerConfig
    from concordctl.runs.run import env_info, load_team, make_env

    spec = load_stream(stream)
    team = load_team(spec)
    learner = Vanilla(LearnerConfig.from_overrides(LEARNER, "test"), env_info(make_env(spec, team, 1, 0)), 3, 0)
    members = np.array([0, 0, 1, 2, 2, 1])
    p = learner.actor_params(0)
    runs = []
    for kw in ({"params": p}, {"groups": [(p, 0, 2), (p, 2, 3), (p, 3, 6)]}):
        learner.gen.manual_seed(5)
        runs.append(learner.rollout(make_env(spec, team, 6, 1), members, 0.1, **kw)[0])
    assert np.array_equal(runs[0].ai_actions, runs[1].ai_actions) and np.array_equal(runs[0].records, runs[1].records)


@pytest.mark.parametrize("algo", ["concord", "oracle"])
def test_batched_evaluation_is_deterministic_and_fills_every_cell(stream, tmp_path, monkeypatch, algo):
    spec = load_stream(stream)
    run, cfg = prepare_run(spec, algo, 0, {}, tmp_path / "r", False, False)
    train(run, cfg)
    calls = []
    first = matrix.evaluate_run(run, episodes=3, progress=lambda d, n: calls.append((d, n)))
    assert first == matrix.evaluate_run(run, episodes=3)
    assert all(len(first["episodes"][i][t]) == 3 for i in range(3) for t in range(3))
    assert calls[-1] == (1, 1) and any(0 < d < n for d, n in calls)
    # checkpoints split over several batched rollouts still give every cell its episodes
    monkeypatch.setattr(matrix, "MAX_ENVS", 9)
    split = matrix.evaluate_run(run, episodes=3)
    assert all(len(split["episodes"][i][t]) == 3 for i in range(3) for t in range(3))


def test_a_step_of_stacked_actors_is_each_actors_own_step():
    from concordctl.learners.nets import actor_step, actor_step_groups, init_actor_params

    gen = torch.Generator().manual_seed(0)
    actors = [init_actor_params(7, 5, 3, gen) for _ in range(3)]
    x, h = torch.randn(3, 4, 7, generator=gen), torch.randn(3, 4, 5, generator=gen)
    logits, h2 = actor_step_groups({k: torch.stack([a[k] for a in actors]) for k in actors[0]}, x, h)
    for g, a in enumerate(actors):
        want_logits, want_h = actor_step(a, x[g], h[g])
        assert torch.allclose(logits[g], want_logits, atol=1e-5) and torch.allclose(h2[g], want_h, atol=1e-5)


def test_profile_prints_where_the_time_went(stream, tmp_path):
    res = CliRunner().invoke(app, ["train", "--stream", str(stream), "--algo", "ewc", "--out", str(tmp_path / "r"),
                                   "--quiet", "--profile"])
    assert res.exit_code == 0, res.output
    state = json.loads((tmp_path / "r" / "state.json").read_text())
    assert {"setup", "rollout", "critic", "actor", "ewc_fisher", "checkpoint"} <= set(state["seconds"])
    assert sum(v for k, v in state["seconds"].items() if k != "total") <= state["seconds"]["total"] + 1e-6
    out = res.output
    assert "where the time went" in out
    for part in ("rollout", "critic", "actor", "EWC's Fisher", "evaluation", "total"):
        assert part in out
