"""The quick start's orchestration: which commands it runs, and what it reuses (the pipeline itself
is the commands' own tests; a full quick start takes minutes)."""

from __future__ import annotations

import json
import os
import time
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from concordctl.cli import quickstart as qs
from concordctl.cli.main import app


@pytest.fixture
def recorded(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    calls: list[list[str]] = []
    monkeypatch.setattr(qs, "_invoke", lambda args: calls.append(list(args)))
    import concordctl.streams

    monkeypatch.setattr(concordctl.streams, "load_stream", lambda *a, **k: SimpleNamespace(name="quickstart"))
    return calls


def _finished(run, evaluated: bool):
    (run / "eval").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "state.json").write_text(json.dumps({"finished_tasks": 3, "total_tasks": 3, "complete": True}))
    if evaluated:
        time.sleep(0.01)
        (run / "eval" / "matrix.json").write_text(json.dumps({"complete": True}))
        now = time.time() + 1
        os.utime(run / "eval" / "matrix.json", (now, now))


def test_fresh_quick_start_runs_every_stage(recorded):
    assert CliRunner().invoke(app, ["quickstart"]).exit_code == 0
    assert recorded[0] == ["zoo", "build", "--layout", "cramped_room", "--scripted"]
    assert ["train", "--stream", "quickstart", "--algo", "concord", "--seed", "0"] in recorded
    assert ["train", "--stream", "quickstart", "--algo", "vanilla", "--seed", "0"] in recorded
    assert ["eval", "matrix", "--run", os.path.join("results", "quickstart__concord__s0")] in recorded
    assert recorded[-1][:3] == ["report", "--runs", "results/quickstart__*"]


def test_existing_runs_are_reused_interrupted_ones_resumed_and_force_redoes(recorded, tmp_path):
    _finished(tmp_path / "results" / "quickstart__concord__s0", evaluated=True)
    interrupted = tmp_path / "results" / "quickstart__vanilla__s0"
    interrupted.mkdir(parents=True)
    (interrupted / "config.json").write_text("{}")
    assert CliRunner().invoke(app, ["quickstart"]).exit_code == 0
    trains = [c for c in recorded if c[0] == "train"]
    assert trains == [["train", "--stream", "quickstart", "--algo", "vanilla", "--seed", "0", "--resume"]]
    evals = [c for c in recorded if c[0] == "eval"]
    assert evals == [["eval", "matrix", "--run", os.path.join("results", "quickstart__vanilla__s0")]]
    recorded.clear()
    assert CliRunner().invoke(app, ["quickstart", "--force"]).exit_code == 0
    trains = [c for c in recorded if c[0] == "train"]
    assert len(trains) == 2 and all(c[-1] == "--force" for c in trains)
    assert len([c for c in recorded if c[0] == "eval"]) == 2
