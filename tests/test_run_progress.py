"""What a training run tells its user and records: the exact budget, a plain line per teammate
without a terminal, the run's log and the recogniser's bounded cost."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.learners.run import budget_note, planned_task_steps, prepare_run, train
from concordctl.streams import load_stream
from concordctl.zoo.policies import CategoricalPolicy, to_arrays
from concordctl.zoo.store import PolicyRecord, ZooWriter

LEARNER = {"batch_episodes": 4, "minibatches": 2, "recogniser_train_episodes": 3, "recogniser_val_episodes": 1,
           "recogniser_epochs": 3, "clear_replay_episodes": 4, "ewc_batches": 2, "critic_hidden": 32,
           "buffer_episodes": 16, "threads": 1, "rollout_batches": 1}


def _policy(name: str, logits) -> PolicyRecord:
    net = CategoricalPolicy(logits=logits)
    return PolicyRecord(id=f"cramped_room/{name}/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance={"kind": "scripted", "layout": "cramped_room",
                                                           "checkpoint": "final"})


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
