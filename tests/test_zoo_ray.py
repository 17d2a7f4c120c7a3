"""``zoo build --backend ray`` on a real local Ray cluster (no mocks): the MEP and HSP stages as Ray
tasks store the records of a build in one process, a build killed on the driver continues from
the snapshot its task sent back, and an address where no Ray answers is one error."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from concordctl.zoo import build as b
from concordctl.zoo.ppo import PPOConfig
from concordctl.teammates.store import Zoo


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def same_zoo(one: Path, two: Path) -> None:
    with Zoo(one) as a, Zoo(two) as c:
        assert a.ids() == c.ids()
        for i in a.ids():
            pa, pc = a.policy(i), c.policy(i)
            assert pa.stats == pc.stats and pa.provenance == pc.provenance, i
            assert pa.params.keys() == pc.params.keys()
            assert all(np.array_equal(pa.params[k], pc.params[k]) for k in pa.params), i


BUDGET = "19200"  # 3 PPO updates a stage, a snapshot after each
ARGS = ["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--hsp", "1", "--hsp-candidates", "2",
        "--budget", BUDGET]


@pytest.fixture(scope="module")
def local_zoo(tmp_path_factory) -> Path:
    """The zoo of the build in one process (--jobs 1), to compare the Ray builds with."""
    out = tmp_path_factory.mktemp("local") / "local.h5"
    r = cli(*ARGS, "--jobs", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def test_a_ray_build_stores_the_records_of_a_local_build(cluster, local_zoo, tmp_path):
    on_ray = tmp_path / "ray.h5"
    r = cli(*ARGS, "--backend", "ray", "--address", cluster, "--out", str(on_ray))
    assert r.returncode == 0, r.stderr
    assert "MEP and HSP as Ray tasks on 1 node, 2 CPUs" in r.stdout
    said = r.stdout + r.stderr  # the stage summaries print through the progress display (stderr)
    assert "MEP: 38,400 env steps" in said and "HSP: 38,400 env steps" in said and "kept 1 of 2" in said
    with Zoo(on_ray) as z:
        assert len(z.ids()) == 9  # 2 MEP members and 1 HSP policy, init / mid / final each
    same_zoo(local_zoo, on_ray)
    assert [p.name for p in tmp_path.iterdir()] == ["ray.h5"]  # no snapshot, no lock left


def test_a_ray_build_killed_on_the_driver_continues_from_its_snapshot(cluster, local_zoo, tmp_path):
    """The driver is killed once its MEP task has sent a snapshot back; the rerun (as a library call)
    starts the task from that snapshot, not from the start, and stores the zoo of a build never
    interrupted."""
    out = tmp_path / "z.h5"
    snap = tmp_path / ".z.h5.mep2.resume.npz"
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", *ARGS, "--backend", "ray",
                             "--address", cluster, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 180
        while not snap.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, f"the build ended before it could be killed: {proc.stderr.read()[-2000:]}"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert not out.exists() and snap.exists()

    events = []
    res = b.build_zoo(b.BuildRequest("cramped_room", mep=2, hsp=1, hsp_candidates=2, budget=BUDGET, backend="ray",
                                     address=cluster, out=out), events.append)
    assert b.SnapshotFound("MEP", snap) in events
    first = next(e for e in events if isinstance(e, b.StageProgress) and e.stage == "mep")
    update = PPOConfig.envs_per_member * PPOConfig.rollout  # env steps per member and update
    assert first.total == 3 * update and first.done >= 2 * update  # continued after an update it had done
    assert len(res.records) == 9 and sorted(p.name for p in tmp_path.iterdir()) == ["z.h5"]
    same_zoo(local_zoo, out)


def test_a_ray_address_that_does_not_answer_is_one_error(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nothing listens there
    t0 = time.time()
    r = cli("zoo", "build", "--layout", "cramped_room", "--scripted", "--mep", "1", "--backend", "ray",
            "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "z.h5"))
    assert time.time() - t0 < 30
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: --address 127.0.0.1:{port}: no Ray cluster answers"), \
        r.stderr
    assert list(tmp_path.iterdir()) == []  # refused before any stage: not even the scripted one is stored


def test_a_ray_option_without_ray_is_one_error_naming_it(tmp_path):
    r = cli("zoo", "build", "--layout", "cramped_room", "--mep", "1", "--address", "auto", "--out",
            str(tmp_path / "z.h5"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and lines == ["error: --address auto: only with --backend ray (the cluster its stages "
                                           "run on)"], r.stderr
    assert list(tmp_path.iterdir()) == []


def _ppid(pid: int) -> int:
    try:
        return int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def _task_pids(name: str) -> list[int]:
    """Pids of this test's Ray workers (descendants of this process, whose raylet the cluster
    fixture started) running a task of function ``name``: Ray titles them ``ray::name``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
        except OSError:
            continue
        if not cmd.startswith(f"ray::{name}"):
            continue
        pid = up = int(d.name)
        while up > 1 and up != os.getpid():
            up = _ppid(up)
        if up == os.getpid():
            pids.append(pid)
    return pids


@pytest.mark.slow
def test_a_stage_whose_worker_is_killed_is_retried_from_its_snapshot(cluster, local_zoo, tmp_path):
    """The workers of both stage tasks killed by pid once the MEP task's first snapshot reached the
    driver: Ray retries the tasks, the MEP one continues from that snapshot (its first update is
    not trained twice), and the zoo is that of a build never interrupted."""
    import threading

    out = tmp_path / "z.h5"
    snap = tmp_path / ".z.h5.mep2.resume.npz"
    events, failed = [], []

    def build():
        try:
            b.build_zoo(b.BuildRequest("cramped_room", mep=2, hsp=1, hsp_candidates=2, budget=BUDGET,
                                       backend="ray", address=cluster, out=out), events.append)
        except BaseException as exc:  # reported below
            failed.append(exc)

    driver = threading.Thread(target=build)
    driver.start()
    deadline = time.time() + 180
    while not snap.exists() and driver.is_alive() and time.time() < deadline:
        time.sleep(0.05)
    assert snap.exists() and driver.is_alive(), failed
    workers = _task_pids("stage_task")
    assert len(workers) == 2, workers  # the MEP and the HSP task
    for pid in workers:
        os.kill(pid, signal.SIGKILL)
    driver.join(timeout=300)
    assert not driver.is_alive() and not failed, failed
    update = PPOConfig.envs_per_member * PPOConfig.rollout
    mep_done = [e.done for e in events if isinstance(e, b.StageProgress) and e.stage == "mep"]
    assert mep_done.count(update) == 1, mep_done  # retried from the snapshot, not from the start
    assert sorted(p.name for p in tmp_path.iterdir()) == ["z.h5"]
    same_zoo(local_zoo, out)
