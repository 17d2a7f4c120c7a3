"""``concordctl sweep`` on a real local Ray cluster and on the local backend: the runs' files equal
those of the same runs trained one by one, a worker killed mid-run costs only its teammate, an
interrupted sweep finishes only what was missing, and bad sweep files give one error."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.evaluation.matrix import evaluate_run
from concordctl.runs.run import prepare_run, train
from concordctl.streams import load_stream
from concordctl.teammates.policies import CategoricalPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord, ZooWriter

LEARNER = {"batch_episodes": 4, "minibatches": 2, "critic_hidden": 32, "buffer_episodes": 16, "rollout_batches": 1,
           "ewc_batches": 2}
# fields that say when or how fast, not what was learned
TIME_FIELDS = {"steps_per_s", "task_seconds", "seconds"}  # state.json: seconds by part


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """Two scripted teammates on cramped_room; ``tiny.yaml`` (160 steps a teammate, seconds) and
    ``long.yaml`` (12800, long enough to kill a worker in the middle of its second teammate: at 3200
    its second teammate took 1.6 s on an idle EPYC, and the driver's status missed it)."""
    d = tmp_path_factory.mktemp("sweep")
    with ZooWriter(d / "cramped_room.h5") as w:
        for name, logits in (("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]), ("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0])):
            net = CategoricalPolicy(logits=logits)
            w.put(PolicyRecord(f"cramped_room/{name}/final", net.architecture(), "lossless", to_arrays(net),
                               {"kind": "scripted", "layout": "cramped_room", "checkpoint": "final"}))
    for name, steps in (("tiny", 160), ("long", 12800)):
        spec = {"name": name, "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
                "zoo": str(d / "cramped_room.h5"), "teammates": ["cramped_room/mover/final", "cramped_room/sitter/final"],
                "steps_per_teammate": steps, "eval": {"test_episodes": 2, "recognition_episodes": 2},
                "learner": LEARNER}
        (d / f"{name}.yaml").write_text(yaml.safe_dump(spec))
    return d


def _npz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _content(run: Path) -> dict:
    """Every file of a run folder by relative path: arrays, JSON without the time fields, JSON lines."""
    out = {}
    for p in sorted(run.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(run).as_posix()
        if p.suffix == ".npz":
            out[rel] = {k: v.tolist() for k, v in _npz(p).items()}
        elif p.suffix == ".json":
            d = json.loads(p.read_text())
            out[rel] = {k: v for k, v in d.items() if k not in TIME_FIELDS} if isinstance(d, dict) else d
        elif p.suffix == ".jsonl":
            out[rel] = [{k: v for k, v in json.loads(l).items() if k not in TIME_FIELDS}
                        for l in p.read_text().splitlines()]
        elif p.suffix == ".csv":
            out[rel] = p.read_text()
    return out


def _alone(tiny: Path, stream: str, algo: str, seed: int, out: Path) -> Path:
    """The run trained and evaluated by itself in this process, as `train --threads 1` + `eval matrix`."""
    spec = load_stream(tiny / f"{stream}.yaml")
    run, config = prepare_run(spec, algo, seed, {"threads": 1}, out / f"{stream}__{algo}__s{seed}", False, False)
    train(run, config)
    evaluate_run(run)
    return run


def _sweep(*args: str) -> tuple[int, dict, str]:
    res = CliRunner().invoke(app, ["sweep", *args, "--json"])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    out = res.stdout.strip().splitlines()
    return res.exit_code, (json.loads(out[-1]) if out else {}), res.output


def test_ray_and_local_sweeps_equal_the_runs_trained_one_by_one(tiny, cluster, tmp_path):
    grid = ["--streams", str(tiny / "tiny.yaml"), "--algos", "vanilla,ewc", "--seeds", "0,1"]
    code, ray_out, text = _sweep(*grid, "--backend", "ray", "--address", cluster, "--results", str(tmp_path / "ray"))
    assert code == 0, text
    assert ray_out["counts"] == {"done": 4} and ray_out["backend"] == "ray"
    runs = sorted(r["run"] for r in ray_out["runs"])
    assert runs == sorted(f"tiny__{a}__s{s}" for a in ("vanilla", "ewc") for s in (0, 1))
    for r in ray_out["runs"]:
        assert r["starts"] == [0] and r["node"] and r["metrics"] is not None
        assert len(r["bytes_sent"]) == 3 and all(b > 0 for b in r["bytes_sent"])  # 2 teammates, then the matrix
        state = json.loads((tmp_path / "ray" / r["run"] / "state.json").read_text())
        assert r["steps_per_s"] == state["steps_per_s"]  # the run's mean, not its last progress record's
    assert Path(ray_out["report"]).exists()  # the report of the whole grid
    assert "tiny" in Path(ray_out["report"]).read_text()

    # the local backend (a process per run) on seed 1's two runs, side by side
    local = grid[:4] + ["--seeds", "1"]
    code, local_out, text = _sweep(*local, "--backend", "local", "--jobs", "2", "--no-report",
                                   "--results", str(tmp_path / "local"))
    assert code == 0 and local_out["counts"] == {"done": 2}, text
    for name in runs:
        algo, seed = name.split("__")[1], int(name.rsplit("__s", 1)[1])
        alone = _content(_alone(tiny, "tiny", algo, seed, tmp_path / "alone"))
        assert "eval/matrix.json" in alone and "checkpoints/task-02/weights.npz" in alone
        by_ray = _content(tmp_path / "ray" / name)
        assert by_ray.keys() == alone.keys()
        for rel in alone:
            assert by_ray[rel] == alone[rel], (name, rel)
        if seed == 1:
            by_local = _content(tmp_path / "local" / name)
            assert by_local.keys() == alone.keys()
            for rel in alone:
                assert by_local[rel] == alone[rel], (name, rel)
    # a second sweep over the same folders has nothing left to do
    code, again, _ = _sweep(*local, "--backend", "local", "--no-report", "--results", str(tmp_path / "local"))
    assert code == 0 and again["counts"] == {"reused": 2}


def _status(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _driver(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "sweep", *args],
                            stdout=subprocess.PIPE, stderr=log.open("w"), text=True)


def _wait_for(proc: subprocess.Popen, status: Path, ok, what: str, log: Path) -> dict:
    for _ in range(2400):
        s = _status(status)
        if s and ok(s):
            return s
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"never saw {what}: {_status(status)} / {log.read_text()[-2000:]}")


def _finish(proc: subprocess.Popen, timeout: float, log: Path) -> str:
    """The driver's stdout once it exits; killed if it is still running after ``timeout`` seconds
    (a driver left running would load the machine for the rest of the suite)."""
    try:
        return proc.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError(f"the sweep was still running after {timeout:.0f} s: {log.read_text()[-2000:]}") from None


def test_a_worker_killed_mid_run_costs_only_its_teammate(tiny, cluster, tmp_path):
    results = tmp_path / "results"
    log = tmp_path / "driver.log"
    proc = _driver(["--streams", str(tiny / "long.yaml"), "--algos", "vanilla", "--seeds", "0", "--backend", "ray",
                    "--address", cluster, "--results", str(results), "--no-report", "--json"], log)
    status = results / ".sweeps" / "sweep.json"
    # the first teammate is with the driver and the second one is being trained: kill the worker
    s = _wait_for(proc, status, lambda s: s["runs"][0]["finished_teammates"] == 1 and s["runs"][0]["pid"]
                  and s["runs"][0]["state"] == "running", "the second teammate start", log)
    pid = s["runs"][0]["pid"]
    assert pid != proc.pid
    os.kill(pid, signal.SIGKILL)
    out = _finish(proc, 600, log)
    assert proc.returncode == 0, log.read_text()[-3000:]
    summary = json.loads(out.strip().splitlines()[-1])
    run = summary["runs"][0]
    assert run["state"] == "done" and run["starts"] == [0, 1]  # the retry resumed from teammate 1
    alone = _content(_alone(tiny, "long", "vanilla", 0, tmp_path / "alone"))
    swept = _content(results / "long__vanilla__s0")
    assert swept.keys() == alone.keys()
    for rel in alone:
        assert swept[rel] == alone[rel], rel


def test_an_interrupted_sweep_finishes_only_what_was_missing(tiny, cluster, tmp_path):
    results = tmp_path / "results"
    log = tmp_path / "driver.log"
    # two runs on the cluster's two CPUs, their files through a filesystem (--storage, a file://
    # URI) rather than the object store: interrupted once one of them is past its first teammate
    staging = tmp_path / "shared"
    grid = ["--streams", str(tiny / "long.yaml"), "--algos", "vanilla", "--seeds", "0,1", "--backend", "ray",
            "--address", cluster, "--results", str(results), "--storage", staging.as_uri(), "--no-report"]
    proc = _driver(grid, log)
    status = results / ".sweeps" / "sweep.json"
    s = _wait_for(proc, status, lambda s: any(r["state"] == "running" and r["finished_teammates"] == 1
                                              for r in s["runs"]), "a run past its first teammate", log)
    ahead = next(r["run"] for r in s["runs"] if r["finished_teammates"] == 1)
    os.kill(proc.pid, signal.SIGINT)  # Ctrl-C on the driver
    _finish(proc, 120, log)
    said = " ".join(log.read_text().split())
    assert proc.returncode == 130, said[-2000:]
    assert "interrupted" in said and "To resume" in said and "sweep --streams" in said
    before = {r["run"]: r for r in _status(status)["runs"]}
    # the run seen past its first teammate was stopped; the other one may have finished meanwhile on
    # a loaded machine (then the rerun reuses it)
    assert before[ahead]["state"] == "interrupted" and before[ahead]["finished_teammates"] >= 1, before
    assert all(r["state"] in ("interrupted", "done") for r in before.values()), before
    kept = {p: p.stat().st_mtime_ns for p in (results / ahead / "checkpoints").rglob("*") if p.is_file()}
    assert kept  # its first teammate survived the interruption

    code, out, text = _sweep(*grid)
    stopped = [name for name, r in before.items() if r["state"] == "interrupted"]
    assert code == 0 and out["counts"] == {"done": len(stopped), **({"reused": 2 - len(stopped)} if len(stopped) < 2
                                                                      else {})}, text
    for r in out["runs"]:  # each stopped run resumed from what it had finished, not from scratch
        if r["run"] in stopped:
            assert r["starts"] == [before[r["run"]]["finished_teammates"]]
    assert {p: p.stat().st_mtime_ns for p in kept} == kept  # the finished teammate was not trained again
    assert not [p for p in staging.rglob("*") if p.is_file()]  # every transfer was read and deleted
    code, out, _ = _sweep(*grid)
    assert code == 0 and out["counts"] == {"reused": 2}


def test_a_failing_run_is_reported_with_its_log_and_the_others_finish(tiny, cluster, tmp_path):
    """A run whose first teammate's weights file is not an npz file fails with one line and its
    log's path; the other run of the sweep finishes."""
    from concordctl.runs.run import run_config

    results = tmp_path / "results"
    broken = results / "tiny__vanilla__s0"
    (broken / "checkpoints" / "task-01").mkdir(parents=True)
    config = run_config(load_stream(tiny / "tiny.yaml"), "vanilla", 0, {"threads": 1})
    (broken / "config.json").write_text(json.dumps(config))
    (broken / "state.json").write_text(json.dumps({"finished_tasks": 1, "total_tasks": 2, "complete": False}))
    (broken / "checkpoints" / "task-01" / "meta.json").write_text("{}")
    (broken / "checkpoints" / "task-01" / "weights.npz").write_bytes(b"not an npz file")
    code, out, text = _sweep("--streams", str(tiny / "tiny.yaml"), "--algos", "vanilla", "--seeds", "0,1",
                             "--backend", "ray", "--address", cluster, "--results", str(results), "--no-report")
    assert code == 1, text
    runs = {r["run"]: r for r in out["runs"]}
    assert runs["tiny__vanilla__s1"]["state"] == "done"
    bad = runs["tiny__vanilla__s0"]
    assert bad["state"] == "failed" and "weights.npz: not a readable weights file" in bad["error"]
    assert "\n" not in bad["error"] and "Traceback" in Path(bad["log"]).read_text()


def test_a_sweep_into_a_run_folder_another_process_writes_into_is_refused_before_anything_is_written(
        tiny, tmp_path, monkeypatch, capsys):
    """The driver takes every run folder's writer lock before it writes or deletes anything, as ``train``
    does: while another process holds one (a ``train`` of it; here the test holds its lock), the sweep
    is refused with exit 2 and one line naming the folder, even with --force, and nothing is written."""
    from concordctl.cli.main import main
    from concordctl.runs.runfolder import lock_run

    results = tmp_path / "results"
    busy = results / "tiny__vanilla__s1"
    busy.mkdir(parents=True)
    (busy / "train.log").write_text("another writer's log\n")
    for extra in ([], ["--force"]):
        monkeypatch.setattr(sys, "argv", ["concordctl", "sweep", "--streams", str(tiny / "tiny.yaml"), "--algos",
                                          "vanilla", "--seeds", "0,1", "--jobs", "2", "--results", str(results),
                                          "--no-report", "--json", *extra])
        with lock_run(busy), pytest.raises(SystemExit) as exc:
            main()
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2 and err.startswith("error:") and "\n" not in err and str(busy) in err, err
        assert sorted(p.name for p in results.iterdir()) == ["tiny__vanilla__s1"]  # no other folder, no status
        assert (busy / "train.log").read_text() == "another writer's log\n" and len(list(busy.iterdir())) == 1
    # and once it is free, the sweep runs both
    code, out, text = _sweep("--streams", str(tiny / "tiny.yaml"), "--algos", "vanilla", "--seeds", "0,1",
                             "--jobs", "2", "--results", str(results), "--no-report")
    assert code == 0 and [r["state"] for r in out["runs"]] == ["done", "done"], text


def test_a_worker_reports_every_kind_of_progress_record_even_the_recognisers_phases(tiny, tmp_path, monkeypatch):
    """Concord's recogniser reports ``event: phase`` records (no step counts) after each teammate; a
    worker that reports every record (no throttling) must pass them on, not fail on them, and the
    driver's state shows the phase while it runs (this failed a real Concord run of the #21 grid,
    whose recogniser trains for minutes, where the tiny runs above never outlast the 1 s throttle)."""
    from concordctl.sweep import worker
    from concordctl.sweep.progress import RunState

    monkeypatch.setattr(worker, "PROGRESS_EVERY_S", 0.0)
    run_dir, config = prepare_run(load_stream(tiny / "tiny.yaml"), "concord", 0, {"threads": 1},
                                  tmp_path / "tiny__concord__s0", False, False)
    got = []
    out = worker.run_in_place({"run_dir": str(run_dir), "config": config}, got.append)
    assert out["run_state"]["complete"] and (run_dir / "eval" / "matrix.json").exists()
    phases = [r["phase"] for r in got if r.get("phase")]
    assert any(p.startswith("recogniser: training ") for p in phases), phases
    s = RunState("r", "tiny", "concord", 0, 2, str(run_dir))
    for rec in got:
        s.update(rec)
        if rec.get("phase"):
            assert s.where().endswith(": " + rec["phase"]) and s.task_steps >= 0
    assert s.state == "evaluating" and s.phase is None and s.finished_teammates == 2
    # the three kinds of record, one by one
    it = {"stage": 1, "tasks": 2, "task_steps": 40, "steps_per_teammate": 160, "steps_per_s": 9.0, "train_return": 1.0}
    assert worker.progress_record(it)["task_steps"] == 40
    assert worker.progress_record({"event": "phase", "stage": 1, "tasks": 2, "phase": "recogniser: training",
                                   "done": 3, "total": 500})["phase"] == "recogniser: training 3/500"
    assert worker.progress_record({"event": "task_done", "stage": 1, "tasks": 2})["done_teammate"] is True


@pytest.mark.parametrize("sweep, message", [
    ({"streams": ["no_such_stream"], "learners": ["vanilla"], "seeds": [0]}, "field 'streams[0]': unknown stream"),
    ({"streams": ["TINY"], "learners": ["vanilla", "dqn"], "seeds": [0]}, "field 'learners[1]': unknown learner 'dqn'"),
    ({"streams": ["TINY"], "learners": ["vanilla", "vanilla"], "seeds": [0]}, "field 'learners[1]': duplicate runs"),
    ({"streams": ["TINY"], "learners": ["vanilla"], "seeds": [0, 0]}, "field 'seeds[1]': duplicate runs"),
    ({"streams": ["TINY"], "learners": ["vanilla"], "seeds": [0, "one"]}, "field 'seeds[1]': expected a non-negative integer"),
    ({"streams": ["TINY"], "learners": ["vanilla"], "seeds": [0.5]}, "field 'seeds[0]': expected a non-negative integer"),
    ({"streams": ["TINY"], "learners": [{"algo": "ewc", "set": {"no_such": 1}}], "seeds": [0]},
     "field 'learners[0].set': unknown learner setting 'no_such'"),
    ({"streams": ["TINY"], "learners": ["vanilla"], "seeds": [0], "budget": 5}, "field 'budget': unknown key"),
    ({"streams": ["TINY"], "learners": ["vanilla"]}, "field 'seeds': missing"),
])
def test_bad_sweep_files_give_one_error_naming_the_field(tiny, tmp_path, monkeypatch, capsys, sweep, message):
    from concordctl.cli.main import main

    sweep = json.loads(json.dumps(sweep).replace("TINY", str(tiny / "tiny.yaml")))
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(sweep))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["concordctl", "sweep", str(path)])
    with pytest.raises(SystemExit) as exc:
        main()
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2
    assert err.startswith("error:") and "\n" not in err and f"{path}: {message}" in err, err
    assert not (tmp_path / "results").exists()  # nothing written


def test_seeds_flag_that_is_not_integers_and_an_address_that_does_not_answer(tiny, tmp_path, monkeypatch, capsys):
    from concordctl.cli.main import main

    monkeypatch.chdir(tmp_path)
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for args, message in ((["--seeds", "0,x"], "--seeds: 'x' is not an integer"),
                          (["--seeds", "0", "--backend", "ray", "--address", f"127.0.0.1:{port}"],
                           f"--address 127.0.0.1:{port}: no Ray cluster answers there")):
        monkeypatch.setattr(sys, "argv", ["concordctl", "sweep", "--streams", str(tiny / "tiny.yaml"),
                                          "--algos", "vanilla", *args])
        with pytest.raises(SystemExit) as exc:
            main()
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2 and err.startswith("error:") and "\n" not in err and message in err, err
    assert not (tmp_path / "results").exists()


def test_the_papers_sweep_file_expands_to_its_grid():
    from concordctl.sweep.spec import load_sweep

    root = Path(__file__).resolve().parents[1]
    spec = load_sweep(root / "sweeps" / "paper_overcooked.yaml")
    assert len(spec.streams) == 4 and len(spec.seeds) == 5
    assert {l.algo for l in spec.learners} >= {"concord", "vanilla", "ewc", "clear", "oracle"}


def test_the_coord_ring_grid_expands_a_seed_at_a_time_on_the_reference_zoo(monkeypatch):
    """sweeps/coord_ring_1M.yaml (#21's grid): run with --seeds S, it expands to the five learners'
    runs of that seed on the twelve teammates of the zoo kept in the repository."""
    from concordctl.sweep.spec import expand, load_sweep

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)  # the streams' zoo paths are relative to where the sweep is run
    spec = load_sweep(root / "sweeps" / "coord_ring_1M.yaml", seeds=["1"])
    jobs = expand(spec, root / "results")
    assert [j.name for j in jobs] == [f"coord_ring_1M__{a}__s1" for a in ("concord", "vanilla", "oracle", "ewc", "clear")]
    assert {(j.teammates, j.steps_per_teammate) for j in jobs} == {(12, 1_000_000)}
    assert all(j.zoo.resolve() == root / "zoo" / "coordination_ring.h5" for j in jobs)


def test_a_sweep_through_storage_equals_a_local_sweep(tiny, cluster, tmp_path):
    """--storage file://...: a temp folder stands in for shared storage (S3, GCS, HDFS or a mount);
    the workers' files go through it, the driver copies them into --results, and every file equals
    the local backend's."""
    grid = ["--streams", str(tiny / "tiny.yaml"), "--algos", "vanilla,clear", "--seeds", "2", "--no-report"]
    staging = tmp_path / "shared"
    code, out, text = _sweep(*grid, "--backend", "ray", "--address", cluster, "--storage", staging.as_uri(),
                             "--results", str(tmp_path / "ray"))
    assert code == 0 and out["counts"] == {"done": 2}, text
    for r in out["runs"]:
        assert r["starts"] == [0] and len(r["bytes_sent"]) == 3 and all(b > 0 for b in r["bytes_sent"])
    assert not [p for p in staging.rglob("*") if p.is_file()]  # the transfers and the zoo were deleted
    code, local, text = _sweep(*grid, "--backend", "local", "--jobs", "2", "--results", str(tmp_path / "local"))
    assert code == 0 and local["counts"] == {"done": 2}, text
    for name in ("tiny__vanilla__s2", "tiny__clear__s2"):
        by_storage, by_local = _content(tmp_path / "ray" / name), _content(tmp_path / "local" / name)
        assert "eval/matrix.json" in by_local and "checkpoints/task-02/weights.npz" in by_local
        assert by_storage.keys() == by_local.keys()
        for rel in by_local:
            assert by_storage[rel] == by_local[rel], (name, rel)
    # a plain path is the same filesystem: the finished runs are reused, nothing is sent
    code, again, _ = _sweep(*grid, "--backend", "ray", "--address", cluster, "--storage", str(staging),
                            "--results", str(tmp_path / "ray"))
    assert code == 0 and again["counts"] == {"reused": 2}


@pytest.mark.parametrize("args, message", [
    (["--backend", "ray", "--storage", "s4://bucket/runs"],
     "--storage s4://bucket/runs: cannot open it (Unrecognized filesystem type in URI: s4://bucket/runs); "
     "allowed: a folder path, or a URI that pyarrow.fs opens: file://"),
    (["--backend", "ray", "--storage", "ftp://host/runs"], "allowed: a folder path, or a URI that pyarrow.fs opens"),
    (["--storage", "file:///tmp"], "--storage needs --backend ray"),
])
def test_a_bad_storage_gives_one_error_naming_the_option(tiny, tmp_path, monkeypatch, capsys, args, message):
    from concordctl.cli.main import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["concordctl", "sweep", "--streams", str(tiny / "tiny.yaml"), "--algos", "vanilla",
                                      "--seeds", "0", *args])
    with pytest.raises(SystemExit) as exc:
        main()
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and err.startswith("error:") and "\n" not in err and message in err, err
    if "allowed" in message:
        assert all(s in err for s in ("s3://", "gs://", "hdfs://"))
    assert not (tmp_path / "results").exists()  # nothing written


def test_an_address_where_something_else_listens_gives_one_error(tiny, tmp_path):
    """A TCP port that accepts connections but is not Ray (ray.init alone would wait there for
    minutes): the driver says so and stops."""
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]
    held = []

    def accept() -> None:  # accept and say nothing, like a stuck service
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        res = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "sweep", "--streams", str(tiny / "tiny.yaml"),
                              "--algos", "vanilla", "--seeds", "0", "--backend", "ray", "--address", f"127.0.0.1:{port}"],
                             cwd=tmp_path, capture_output=True, text=True, timeout=60)
    finally:
        server.close()
        for c in held:
            c.close()
    err = res.stderr.strip()
    assert res.returncode == 2, err
    assert err.startswith("error:") and "\n" not in err, err
    assert f"--address 127.0.0.1:{port}: something listens there but it is not a Ray cluster" in err
    assert held  # the driver did reach the listener
    assert not (tmp_path / "results").exists()
