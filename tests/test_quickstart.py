"""The quick start's orchestration: which commands it runs, and what it reuses (the pipeline itself
is the commands' own tests; a full quick start takes minutes)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from concordctl.cli import quickstart as qs
from concordctl.cli.main import app
from concordctl.zoo.build import BuildRequest


@pytest.fixture
def recorded(tmp_path, monkeypatch):
    """The quick start with its steps' library calls recorded instead of run: the zoo build's request,
    each run trained here (algo, seed, threads, resume, force) or side by side (its `train` arguments),
    each run evaluated, and the report's runs and folder."""
    monkeypatch.chdir(tmp_path)
    calls: list = []
    import concordctl.cli.eval
    import concordctl.cli.report
    import concordctl.cli.train
    import concordctl.report
    import concordctl.zoo.build
    from concordctl.zoo.build import BuildResult

    def build_zoo(req, on_event):
        calls.append(("zoo", req))
        return BuildResult(Path("zoo/cramped_room.h5"), [], ["the scripted teammates (no budget: rule-based)"])

    monkeypatch.setattr(concordctl.zoo.build, "build_zoo", build_zoo)
    monkeypatch.setattr(concordctl.cli.train, "train_and_show", lambda spec, algo, seed, overrides, run_dir, **kw:
                        calls.append(("train", algo, seed, overrides["threads"], kw["resume"], kw["force"])))
    monkeypatch.setattr(concordctl.cli.eval, "evaluate_with_progress", lambda run: calls.append(("eval", run)))
    monkeypatch.setattr(concordctl.cli.eval, "print_matrix", lambda run, result: None)
    monkeypatch.setattr(concordctl.report, "build_report", lambda patterns, out, reference: calls.append(
        ("report", patterns, out, reference)))
    monkeypatch.setattr(concordctl.cli.report, "print_report", lambda rep, reference: None)
    monkeypatch.setattr(qs, "_train_parallel", lambda jobs, workers, total: calls.extend(
        list(args) + [f"parallel x{workers} of {total}"] for _, args in jobs))
    import concordctl.streams

    monkeypatch.setattr(concordctl.streams, "load_stream",
                        lambda *a, **k: SimpleNamespace(name="quickstart", steps_per_teammate=10, tasks=[1, 2]))
    import concordctl.runs.run

    monkeypatch.setattr(concordctl.runs.run, "run_config", lambda spec, algo, seed, overrides: _config(algo, seed))
    return calls


def _config(algo: str, seed: int, **learner) -> dict:
    """A stand-in for the configuration the quick start's spec gives a run."""
    return {"stream": {"name": "quickstart"}, "algo": algo, "seed": seed, "learner": {"threads": 1, **learner}}


def _finished(run, evaluated: bool, **learner):
    (run / "eval").mkdir(parents=True)
    algo, seed = run.name.split("__")[1], int(run.name.split("__s")[-1])
    (run / "config.json").write_text(json.dumps(_config(algo, seed, **learner)))
    (run / "state.json").write_text(json.dumps({"finished_tasks": 3, "total_tasks": 3, "complete": True}))
    if evaluated:
        time.sleep(0.01)
        (run / "eval" / "matrix.json").write_text(json.dumps({"complete": True}))
        now = time.time() + 1
        os.utime(run / "eval" / "matrix.json", (now, now))


def test_fresh_quick_start_runs_every_stage(recorded):
    result = CliRunner().invoke(app, ["quickstart", "--jobs", "2"])
    assert result.exit_code == 0, result.output
    assert recorded[0] == ("zoo", BuildRequest(layout="cramped_room", scripted=True))
    # the two runs side by side, one torch thread each, their bars sized for 2 teammates x 10 steps
    for algo in ("concord", "vanilla"):
        assert ["train", "--stream", "quickstart", "--algo", algo, "--seed", "0", "--threads", "1",
                "parallel x2 of 20"] in recorded
    assert ("eval", Path("results", "quickstart__concord__s0")) in recorded
    assert recorded[-1] == ("report", ["results/quickstart__*"], Path("results/quickstart-report"), "concord")


def test_one_job_trains_the_runs_one_after_another(recorded):
    assert CliRunner().invoke(app, ["quickstart", "--jobs", "1"]).exit_code == 0
    trains = [c for c in recorded if c[0] == "train"]  # here, one after the other, one thread each
    assert trains == [("train", a, 0, 1, False, False) for a in ("concord", "vanilla")]


def test_existing_runs_are_reused_interrupted_ones_resumed_and_force_redoes(recorded, tmp_path):
    _finished(tmp_path / "results" / "quickstart__concord__s0", evaluated=True)
    interrupted = tmp_path / "results" / "quickstart__vanilla__s0"
    interrupted.mkdir(parents=True)
    (interrupted / "config.json").write_text(json.dumps(_config("vanilla", 0)))
    assert CliRunner().invoke(app, ["quickstart"]).exit_code == 0
    trains = [c for c in recorded if c[0] == "train"]
    assert trains == [("train", "vanilla", 0, 1, True, False)]  # resumed
    evals = [c for c in recorded if c[0] == "eval"]
    assert evals == [("eval", Path("results", "quickstart__vanilla__s0"))]
    recorded.clear()
    assert CliRunner().invoke(app, ["quickstart", "--force", "--jobs", "2"]).exit_code == 0
    trains = [c for c in recorded if c[0] == "train"]
    assert len(trains) == 2 and all("--force" in c for c in trains)
    assert len([c for c in recorded if c[0] == "eval"]) == 2


def test_runs_made_with_other_settings_are_trained_again(recorded, tmp_path):
    """A finished run whose recorded settings are not what the spec gives now (an older
    quickstart.yaml) is trained again from scratch, and so is an interrupted one."""
    _finished(tmp_path / "results" / "quickstart__concord__s0", evaluated=True, lr_anneal=True)
    stale = tmp_path / "results" / "quickstart__vanilla__s0"
    stale.mkdir(parents=True)
    (stale / "config.json").write_text(json.dumps(_config("vanilla", 1)))
    result = CliRunner().invoke(app, ["quickstart", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    trains = [c for c in recorded if c[0] == "train"]
    assert trains == [("train", a, 0, 1, False, True) for a in ("concord", "vanilla")]  # from the start
    said = " ".join(result.output.split())  # the console wraps long lines
    assert "(learner (lr_anneal) differ)" in said and "(seed differ)" in said
    assert len([c for c in recorded if c[0] == "eval"]) == 2


def _tiny_stream(tmp_path):
    import yaml

    from concordctl.teammates.policies import CategoricalPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    with ZooWriter(tmp_path / "z.h5") as w:
        for name, logits in (("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]), ("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0])):
            net = CategoricalPolicy(logits=logits)
            w.put(PolicyRecord(f"cramped_room/{name}/final", net.architecture(), "lossless", to_arrays(net),
                               {"kind": "scripted", "layout": "cramped_room", "checkpoint": "final"}))
    spec = {"name": "tinyqs", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
            "zoo": str(tmp_path / "z.h5"), "teammates": ["cramped_room/mover/final", "cramped_room/sitter/final"],
            "steps_per_teammate": 160, "eval": {"test_episodes": 2, "recognition_episodes": 2},
            "learner": {"batch_episodes": 4, "minibatches": 2, "recogniser_train_episodes": 3,
                        "recogniser_val_episodes": 1, "recogniser_epochs": 3, "critic_hidden": 32,
                        "buffer_episodes": 16, "rollout_batches": 1}}
    path = tmp_path / "tinyqs.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_parallel_training_runs_the_commands_side_by_side(tmp_path, monkeypatch):
    """Two real runs as two processes: both finish and equal a run trained in this process; a
    failing run stops the others with one error naming its log."""
    monkeypatch.chdir(tmp_path)
    stream = _tiny_stream(tmp_path)
    runs = [tmp_path / "results" / f"tinyqs__{a}__s0" for a in ("vanilla", "concord")]
    jobs = [(r, ["train", "--stream", str(stream), "--algo", a, "--threads", "1", "--out", str(r)])
            for r, a in zip(runs, ("vanilla", "concord"))]
    qs._train_parallel(jobs, 2, 320)
    for r in runs:
        assert json.loads((r / "state.json").read_text())["complete"]
        assert (tmp_path / "results" / ".logs" / f"{r.name}.log").exists()
    here = tmp_path / "here"
    assert CliRunner().invoke(app, ["train", "--stream", str(stream), "--algo", "vanilla", "--threads", "1",
                                    "--out", str(here), "--quiet"]).exit_code == 0
    import numpy as np

    ck = "checkpoints/task-02/weights.npz"
    with np.load(runs[0] / ck, allow_pickle=False) as a, np.load(here / ck, allow_pickle=False) as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    from concordctl.errors import ConcordError

    bad = [(tmp_path / "results" / "bad", ["train", "--stream", str(stream), "--algo", "nope"])]
    with pytest.raises(ConcordError, match=r"training .*bad failed .*results/.logs/bad.log"):
        qs._train_parallel(bad, 2, 320)
