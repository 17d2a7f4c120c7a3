"""Bad stores, run folders and output places (issue 19, causes B-F, K, M, N): each one gives exit
code 2, exactly one ``error:`` line naming the file, no traceback, and leaves every file that was
there before byte for byte as it was.  The CLI cases run the real command in a subprocess.

The cases and what each gives are listed in docs/reliability.md."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from concordctl.errors import ConcordError
from concordctl.evaluation.matrix import evaluate_run
from concordctl.fileio import ensure_writable_dir, write_atomic, write_text
from concordctl.runs.run import prepare_run, train
from concordctl.locks import LockHeld, acquire
from concordctl.streams import load_stream
from concordctl.teammates.policies import MAX_PARAMS, CategoricalPolicy, MLPPolicy, build, load_arrays, to_arrays
from concordctl.teammates.store import PolicyRecord, TrajectorySet, Zoo, ZooError, ZooWriter, _digest

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = "cramped_room"
MLP_ID = f"{LAYOUT}/sp-0/final"
from conftest import TINY_LEARNER  # noqa: E402  (the learners' settings for tiny test runs)
# 90 env steps per teammate at horizon 20 is 4.5 episodes: each teammate trains 5 whole episodes
# (a batch of 4, then one), 100 env steps, so the recorded totals are not tasks x budget (cause K)
STEPS = 90


# ---------------------------------------------------------------------------------------- helpers

def cli(*args: str, cwd: Path, ulimit_f: int | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    """``python -m concordctl.cli.main ARGS`` in a subprocess (optionally under ``ulimit -f``, in KiB)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "NO_COLOR": "1"}
    cmd = [sys.executable, "-m", "concordctl.cli.main", *args]
    if ulimit_f is not None:
        cmd = ["bash", "-c", f'ulimit -f {ulimit_f}; exec "$@"', "bash", *cmd]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False)


def refused(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit 2, exactly one ``error:`` line on stderr (naming every needle), no traceback."""
    out = proc.stdout + proc.stderr
    assert "Traceback" not in out, out
    assert proc.returncode == 2, out
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones included) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _categorical(name: str, logits) -> PolicyRecord:
    net = CategoricalPolicy(logits=logits)
    return PolicyRecord(id=f"{LAYOUT}/{name}/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance={"kind": "scripted", "layout": LAYOUT, "checkpoint": "final"})


def _mlp() -> PolicyRecord:
    net = MLPPolicy((5, 4, 26), (64,))
    return PolicyRecord(id=MLP_ID, architecture=net.architecture(), encoding="lossless", params=to_arrays(net),
                        provenance={"kind": "sp", "layout": LAYOUT, "checkpoint": "final", "seed": 0})


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A valid zoo (two categorical teammates, an MLP of 83k parameters, a trajectory set) and a
    2-teammate stream over it."""
    d = tmp_path_factory.mktemp("faults")
    with ZooWriter(d / "zoo.h5") as w:
        w.put(_categorical("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_categorical("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
        w.put(_mlp())
        w.put_trajectories(TrajectorySet("human/t", {"actions": np.zeros((4, 2), np.int8)}, {"kind": "human"}))
    import yaml

    spec = {"name": "tiny", "env": {"family": "overcooked", "layout": LAYOUT, "horizon": 20}, "zoo": "zoo.h5",
            "teammates": [f"{LAYOUT}/mover/final", f"{LAYOUT}/sitter/final"], "steps_per_teammate": STEPS,
            "eval": {"test_episodes": 2, "recognition_episodes": 2}, "learner": TINY_LEARNER}
    (d / "tiny.yaml").write_text(yaml.safe_dump(spec))
    return d


@pytest.fixture
def work(base, tmp_path) -> Path:
    """A fresh copy of the zoo and the stream."""
    for name in ("zoo.h5", "tiny.yaml"):
        shutil.copy(base / name, tmp_path / name)
    return tmp_path


@pytest.fixture(scope="module")
def trained(base, tmp_path_factory) -> Path:
    """A finished Concord run (2 teammates) on the tiny stream."""
    d = tmp_path_factory.mktemp("trained")
    for name in ("zoo.h5", "tiny.yaml"):
        shutil.copy(base / name, d / name)
    _train_in(d)
    return d


def _train_in(d: Path, stop_after: int | None = None) -> Path:
    """Train the tiny stream into ``d/run`` in this process, from ``d`` (the spec's zoo is relative)."""
    cwd = Path.cwd()
    os.chdir(d)
    try:
        spec = load_stream("tiny.yaml")
        run_dir, config = prepare_run(spec, "concord", 0, {}, Path("run"), False, False)
        train(run_dir, config, stop_after=stop_after)
    finally:
        os.chdir(cwd)
    return d / "run"


def _run_copy(trained: Path, tmp_path: Path) -> Path:
    for name in ("zoo.h5", "tiny.yaml"):
        shutil.copy(trained / name, tmp_path / name)
    shutil.copytree(trained / "run", tmp_path / "run")
    return tmp_path


# ------------------------------------------------------------- C: a zoo of the wrong structure or type

def _set_attr(name, value):
    def edit(f):
        del f.attrs[name]
        f.attrs[name] = value
    return edit


def _policies_a_dataset(f):
    del f["policies"]
    f["policies"] = np.zeros(3)


def _soft_link_loop(f):
    f["policies"]["loop"] = h5py.SoftLink("/policies/loop")


def _missing_id(f):
    del f["policies"][MLP_ID.replace("/", "|")].attrs["id"]


def _group_in_params(f):
    f["policies"][MLP_ID.replace("/", "|")]["params"].create_group("sub")


def _dangling_external(f):
    f["trajectories"]["ext"] = h5py.ExternalLink("missing-file.h5", "/x")


def _id_an_array(f):
    g = f["policies"][MLP_ID.replace("/", "|")]
    del g.attrs["id"]
    g.attrs["id"] = np.array([1, 2])


STRUCTURE = {
    "schema_version a string": (_set_attr("schema_version", "1"), "schema_version"),
    "schema_version an array": (_set_attr("schema_version", np.array([1, 1])), "schema_version"),
    "format an array": (_set_attr("format", np.array([b"concordctl-zoo", b"x"])), "format"),
    "policies a dataset": (_policies_a_dataset, "/policies"),
    "a soft-link loop": (_soft_link_loop, "/policies/loop"),
    "a missing id": (_missing_id, "'id'"),
    "an id that is an array": (_id_an_array, "'id'"),
    "a group inside params": (_group_in_params, "params/sub"),
    "a dangling external link": (_dangling_external, "/trajectories/ext"),
}


@pytest.mark.parametrize("case", sorted(STRUCTURE))
def test_a_zoo_of_the_wrong_structure_is_one_error_naming_the_file_and_the_hdf5_path(work, case):
    edit, where = STRUCTURE[case]
    with h5py.File(work / "zoo.h5", "r+") as f:
        edit(f)
    before = snapshot(work)
    for args in (("zoo", "list", "--zoo", "zoo.h5"), ("zoo", "show", MLP_ID, "--zoo", "zoo.h5")):
        refused(cli(*args, cwd=work), "zoo.h5", where)
    assert snapshot(work) == before


def test_a_stream_whose_zoo_is_damaged_is_refused_by_train(work):
    with h5py.File(work / "zoo.h5", "r+") as f:
        _policies_a_dataset(f)
    before = snapshot(work)
    refused(cli("train", "--stream", "tiny.yaml", "--out", "run", "--quiet", cwd=work), "zoo.h5", "/policies")
    assert snapshot(work) == before


@pytest.mark.parametrize("what", ["empty file", "folder", "dangling symlink"])
def test_an_empty_zoo_a_folder_or_a_dangling_link_is_refused(tmp_path, what):
    z = tmp_path / "z.h5"
    if what == "empty file":
        z.write_bytes(b"")
    elif what == "folder":
        z.mkdir()
    else:
        z.symlink_to(tmp_path / "nowhere.h5")
    refused(cli("zoo", "list", "--zoo", "z.h5", cwd=tmp_path), "z.h5")


# ------------------------------------------------------------ D: a small file declaring a huge dataset

def _as_limit():
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (24 << 30, 24 << 30))  # a safety net: 24 GiB of address space


def test_a_small_file_declaring_a_huge_dataset_is_refused_from_its_declared_shape(work):
    with h5py.File(work / "zoo.h5", "r+") as f:
        params = f["policies"][MLP_ID.replace("/", "|")]["params"]
        del params["body.0.weight"]  # 256 GiB declared, nothing stored
        params.create_dataset("body.0.weight", shape=(1 << 20, 1 << 16), dtype="float32", chunks=(64, 64))
    assert (work / "zoo.h5").stat().st_size < 1 << 20
    before = snapshot(work)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "zoo", "show", MLP_ID, "--zoo", "zoo.h5"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=300, preexec_fn=_as_limit)
    refused(proc, "zoo.h5", "body.0.weight", "(1048576, 65536)")
    assert snapshot(work) == before


def test_a_trajectory_set_declaring_more_than_the_limit_is_refused(work):
    with h5py.File(work / "zoo.h5", "r+") as f:
        f["trajectories"]["human|t"].create_dataset("huge", shape=(1 << 24, 1 << 10), dtype="float32",
                                                    chunks=(64, 64))
    with pytest.raises(ZooError, match="declare"):
        Zoo(work / "zoo.h5")


# -------------------------------------------------------------- E: crafted entries with a valid digest

def _forge(f, rid: str, architecture: dict, params: dict[str, np.ndarray]) -> None:
    """Rewrite a policy entry with ``architecture`` and ``params`` and a digest that matches."""
    g = f["policies"][rid.replace("/", "|")]
    rec = {"id": rid, "architecture": architecture, "encoding": str(g.attrs["encoding"]),
           "provenance": json.loads(g.attrs["provenance"]), "stats": json.loads(g.attrs["stats"])}
    g.attrs["architecture"] = json.dumps(architecture, sort_keys=True)
    del g["params"]
    p = g.create_group("params")
    for name, arr in params.items():
        p.create_dataset(name, data=arr)
    g.attrs["sha256"] = _digest(rec, {k: p[k][()] for k in params})


def test_an_architecture_asking_for_a_huge_network_is_refused_before_anything_is_built(work):
    rid = f"{LAYOUT}/mover/final"
    with h5py.File(work / "zoo.h5", "r+") as f:
        _forge(f, rid, {"class": "mlp", "obs_shape": [5, 4, 26], "hidden": [10 ** 9, 10 ** 9],
                        "activation": "tanh", "n_actions": 6}, {})
    with Zoo(work / "zoo.h5") as z:  # the forged digest holds: the architecture check is what refuses it
        g = z._f["policies"][rid.replace("/", "|")]
        assert g.attrs["sha256"] == _digest({"id": rid, "architecture": json.loads(g.attrs["architecture"]),
                                             "encoding": "lossless", "provenance": json.loads(g.attrs["provenance"]),
                                             "stats": {}}, {})
    before = snapshot(work)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "zoo", "show", rid, "--zoo", "zoo.h5"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=300, preexec_fn=_as_limit)
    refused(proc, "zoo.h5", "hidden")
    assert snapshot(work) == before


@pytest.mark.parametrize("dtype", ["compound", "vlen"])
def test_params_of_compound_or_variable_length_type_are_refused(work, dtype):
    rid = f"{LAYOUT}/mover/final"
    if dtype == "compound":
        arr = np.zeros(6, dtype=[("a", "<f4"), ("b", "<f4")])
    else:
        arr = np.array(["a"] * 6, dtype=h5py.string_dtype())
    with h5py.File(work / "zoo.h5", "r+") as f:
        _forge(f, rid, {"class": "categorical", "n_actions": 6}, {"logits": arr})
    before = snapshot(work)
    refused(cli("zoo", "show", rid, "--zoo", "zoo.h5", cwd=work), "zoo.h5", "params/logits")
    assert snapshot(work) == before


def test_architecture_fields_are_bounded_and_the_parameter_count_has_a_ceiling():
    arch = {"class": "mlp", "obs_shape": [5, 4, 26], "activation": "tanh", "n_actions": 6}
    with pytest.raises(ConcordError, match="parameters"):
        build({**arch, "hidden": [4096, 8192]})  # 3.6e7 > MAX_PARAMS, found without allocating it
    with pytest.raises(ConcordError, match="hidden"):
        build({**arch, "hidden": [64] * 100})
    with pytest.raises(ConcordError, match="n_actions"):
        build({**arch, "hidden": [64], "n_actions": 10 ** 9})
    with pytest.raises(ConcordError, match="layer_n"):
        build({"class": "hsp-cnn", "obs_shape": [5, 4, 20], "conv_channels": [8], "hidden": 8, "layer_n": 10 ** 6,
               "n_actions": 6})
    assert MAX_PARAMS >= 2_000_000 and build({**arch, "hidden": [64, 64]}) is not None
    net = CategoricalPolicy()
    with pytest.raises(ConcordError, match="dtype"):
        load_arrays(net, {"logits": np.array(["a"] * 6, dtype=object)})


# ------------------------------------------------------------------------- F: damaged run folders

def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _pickled(path: Path) -> None:
    arrays = {k: v for k, v in np.load(path, allow_pickle=False).items()}
    arrays[sorted(arrays)[0]] = np.array([{"a": 1}], dtype=object)
    np.savez(path, **arrays)


DAMAGE = {
    "finished_tasks a string": ("state.json", lambda p: p.write_text('{"finished_tasks": "abc", "total_tasks": 2}'),
                                "finished_tasks"),
    "state a list": ("state.json", lambda p: p.write_text("[1, 2]"), "object"),
    "finished_tasks beyond the stream": ("state.json", lambda p: p.write_text('{"finished_tasks": 7}'),
                                         "finished_tasks"),
    "weights truncated": ("checkpoints/task-02/weights.npz", _truncate, "weights.npz"),
    "weights bit-flipped": ("checkpoints/task-02/weights.npz", _flip, "weights.npz"),
    "weights pickled": ("checkpoints/task-02/weights.npz", _pickled, "weights.npz"),
    "weights missing": ("checkpoints/task-02/weights.npz", lambda p: p.unlink(), "weights.npz"),
    "weights a folder": ("checkpoints/task-02/weights.npz", lambda p: (p.unlink(), p.mkdir()), "weights.npz"),
    "meta a list": ("checkpoints/task-02/meta.json", lambda p: p.write_text("[]"), "meta.json"),
    "config a list": ("config.json", lambda p: p.write_text("[]"), "config.json"),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_a_damaged_run_folder_is_refused_by_resume_and_eval(trained, tmp_path, case):
    d = _run_copy(trained, tmp_path)
    rel, damage, needle = DAMAGE[case]
    damage(d / "run" / rel)
    before = snapshot(d)
    # the command line: resume (and, for two of the cases, the matrix); the other matrices in process
    refused(cli("train", "--stream", "tiny.yaml", "--algo", "concord", "--out", "run", "--resume", "--quiet",
                cwd=d), needle)
    if case in ("finished_tasks a string", "weights bit-flipped"):
        refused(cli("eval", "matrix", "--run", "run", cwd=d), needle)
    else:
        cwd = Path.cwd()
        os.chdir(d)
        try:
            with pytest.raises(ConcordError, match=needle):
                evaluate_run(Path("run"), episodes=1, recognition_episodes=1)
        finally:
            os.chdir(cwd)
    assert snapshot(d) == before


def test_a_run_folder_that_is_a_file_is_refused(trained, tmp_path):
    d = _run_copy(trained, tmp_path)
    shutil.rmtree(d / "run")
    (d / "run").write_text("not a folder")
    before = snapshot(d)
    refused(cli("train", "--stream", "tiny.yaml", "--out", "run", "--quiet", cwd=d), "run")
    refused(cli("eval", "matrix", "--run", "run", cwd=d), "run")
    assert snapshot(d) == before


# ----------------------------------------------------- K: a resumed run records what an uninterrupted one does

# the fields that legitimately differ between two runs of the same configuration: wall-clock
TIME_FIELDS = {"meta.json": {"task_seconds"}, "curves.jsonl": {"steps_per_s"}, "state.json": {"seconds", "steps_per_s"}}
# the run's log records what happened to it (a resumed run's also says it resumed and when): both
# must have one, but they are not compared
LOG_FILES = {"train.log"}


def _compare_run_folders(a: Path, b: Path) -> None:
    """Every file of two run folders is the same, but for :data:`TIME_FIELDS` and :data:`LOG_FILES`; .npz archives (whose
    zip headers hold the time of writing) are compared array by array."""
    files_a = sorted(str(p.relative_to(a)) for p in a.rglob("*") if p.is_file())
    files_b = sorted(str(p.relative_to(b)) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        pa, pb = a / rel, b / rel
        name = Path(rel).name
        if name.endswith(".npz"):
            with np.load(pa, allow_pickle=False) as x, np.load(pb, allow_pickle=False) as y:
                assert sorted(x.files) == sorted(y.files), rel
                assert all(np.array_equal(x[k], y[k]) for k in x.files), rel
        elif name in LOG_FILES:
            assert pa.stat().st_size > 0 and pb.stat().st_size > 0, rel
        elif name in TIME_FIELDS:
            drop = TIME_FIELDS[name]
            parse = (lambda p: [json.loads(l) for l in p.read_text().splitlines()]) if name.endswith(".jsonl") \
                else (lambda p: [json.loads(p.read_text())])
            strip = lambda recs: [{k: v for k, v in r.items() if k not in drop} for r in recs]
            assert strip(parse(pa)) == strip(parse(pb)), rel
        else:
            assert pa.read_bytes() == pb.read_bytes(), rel


def test_a_resumed_run_writes_the_same_files_and_the_real_step_totals(trained, tmp_path):
    full = trained / "run"
    state = json.loads((full / "state.json").read_text())
    curves = [json.loads(l) for l in (full / "curves.jsonl").read_text().splitlines()]
    assert state["total_steps"] == curves[-1]["total_steps"] == 2 * 100  # 5 episodes of 20 steps per teammate
    d = tmp_path
    for name in ("zoo.h5", "tiny.yaml"):
        shutil.copy(trained / name, d / name)
    run_dir = _train_in(d, stop_after=1)  # as if killed during the second teammate:
    with (run_dir / "curves.jsonl").open("a") as f:  # its first curve line, and one cut by the kill
        f.write(json.dumps({**curves[2], "steps_per_s": 1.0}) + "\n" + '{"stage": 2, "task": 2, "tas')
    proc = cli("train", "--stream", "tiny.yaml", "--algo", "concord", "--out", "run", "--resume", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    _compare_run_folders(full, run_dir)
    assert not list(d.glob(".*lock"))  # the run folder's lock is gone


KILL_STREAM = 2000  # env steps per teammate for the kill test: long enough to be killed inside


@pytest.mark.slow
def test_kill_9_during_the_second_teammate_then_resume_gives_every_file_of_an_uninterrupted_run(base, tmp_path):
    import yaml

    for name in ("zoo.h5",):
        shutil.copy(base / name, tmp_path / name)
    spec = yaml.safe_load((base / "tiny.yaml").read_text())
    spec["steps_per_teammate"] = KILL_STREAM
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(spec))
    args = ("train", "--stream", "tiny.yaml", "--algo", "vanilla", "--quiet")
    assert cli(*args, "--out", "full", cwd=tmp_path).returncode == 0
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", *args, "--out", "cut"], cwd=tmp_path,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    curves = tmp_path / "cut" / "curves.jsonl"
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        if curves.exists() and any(json.loads(l).get("stage") == 2 for l in curves.read_text().splitlines()[:-1]):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed in its second teammate"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (tmp_path / ".cut.lock").exists()  # left by the killed process
    assert not (tmp_path / "cut" / "checkpoints" / "task-02").exists()
    res = cli(*args, "--out", "cut", "--resume", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    _compare_run_folders(tmp_path / "full", tmp_path / "cut")
    assert not (tmp_path / ".cut.lock").exists()


# --------------------------------------------------------------------------- M: one writer at a time

HOLD = textwrap.dedent("""
    import fcntl, os, sys, time
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, str(os.getpid()).encode())
    print("held", flush=True)
    time.sleep(600)
""")


@pytest.fixture
def holder():
    """``holder(lock_file)``: a live process that holds ``lock_file`` as a writer does."""
    procs = []

    def hold(lock: Path) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-c", HOLD, str(lock)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "held"
        procs.append(proc)
        return proc

    yield hold
    for proc in procs:
        proc.kill()
        proc.wait()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_zoo_build_is_refused_at_once_while_another_writer_holds_the_zoo(work, holder):
    lock = work / "zoo.h5.lock"
    other = holder(lock)
    before = snapshot(work)
    err = refused(cli("zoo", "build", "--layout", LAYOUT, "--mep", "1", "--budget", "4000", "--out", "zoo.h5",
                      cwd=work), "zoo.h5", f"pid {other.pid}")
    assert "wait for it" in err
    assert snapshot(work) == before  # no training snapshot: it did not train


def test_a_train_into_a_folder_another_train_writes_is_refused(trained, tmp_path, holder):
    d = _run_copy(trained, tmp_path)
    other = holder(d / ".run.lock")
    before = snapshot(d)
    refused(cli("train", "--stream", "tiny.yaml", "--algo", "concord", "--out", "run", "--resume", "--quiet", cwd=d),
            "run", f"pid {other.pid}")
    assert snapshot(d) == before  # no curve line written twice


def test_the_stale_lock_of_a_killed_writer_is_recovered(work):
    before = (work / "zoo.h5").read_bytes()
    dead = _dead_pid()
    (work / "zoo.h5.lock").write_text(str(dead))
    (work / f".zoo.h5.tmp-{dead}").write_bytes(b"half a copy")
    proc = cli("zoo", "rm", f"{LAYOUT}/sitter/final", "--zoo", "zoo.h5", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in work.iterdir()) == ["tiny.yaml", "zoo.h5"]  # lock and stale copy gone
    assert (work / "zoo.h5").read_bytes() != before
    with Zoo(work / "zoo.h5") as z:
        assert f"{LAYOUT}/sitter/final" not in z and f"{LAYOUT}/mover/final" in z


def test_lock_helper_refuses_a_live_holder_and_takes_over_a_dead_ones(tmp_path, holder):
    lock = tmp_path / "x.lock"
    with acquire(lock, "x", "x") as held:
        assert lock.read_text() == str(os.getpid()) and held.stale_pid is None
        with pytest.raises(LockHeld, match=f"pid {os.getpid()}"):
            acquire(lock, "x", "x")  # a second writer, even in the same process
    assert not lock.exists()
    dead = _dead_pid()
    lock.write_text(str(dead))
    with acquire(lock, "x", "x") as held:
        assert held.stale_pid == dead and lock.read_text() == str(os.getpid())
    other = holder(tmp_path / "y.lock")
    with pytest.raises(LockHeld, match=f"pid {other.pid}"):
        acquire(tmp_path / "y.lock", "y", "y")


# --------------------------------------------------------------------------------- N: a full disk

def test_a_failed_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old\n")

    def full(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(ConcordError, match="No space left"):
        write_atomic(target, full)
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_a_zoo_write_on_a_full_disk_leaves_the_zoo_byte_identical_and_no_lock(work):
    before = snapshot(work)
    assert (work / "zoo.h5").stat().st_size > 100 << 10
    proc = cli("zoo", "rm", f"{LAYOUT}/sitter/final", "--zoo", "zoo.h5", cwd=work, ulimit_f=64)  # 64 KiB
    refused(proc, "zoo.h5")
    assert snapshot(work) == before  # nor lock, nor temporary copy
    proc = cli("zoo", "rm", f"{LAYOUT}/sitter/final", "--zoo", "zoo.h5", cwd=work)  # and the next write works
    assert proc.returncode == 0, proc.stderr


def test_a_zoo_writer_whose_flush_fails_cleans_up(work):
    before = snapshot(work)
    w = ZooWriter(work / "zoo.h5")
    w.__enter__()
    w.remove(f"{LAYOUT}/sitter/final")
    real = w._f

    class Full:
        def flush(self):
            raise OSError(errno.ENOSPC, "No space left on device")

        def close(self):
            real.close()
            raise OSError(errno.ENOSPC, "No space left on device")

    w._f = Full()
    with pytest.raises(ZooError, match="No space left"):
        w.__exit__(None, None, None)
    assert snapshot(work) == before


# ------------------------------------------------------------ B: an output place that cannot be written

def test_ensure_writable_dir_refuses_a_path_under_a_file_and_an_unwritable_folder(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConcordError, match="is a file"):
        ensure_writable_dir(tmp_path / "file" / "out", "--out")
    with pytest.raises(ConcordError, match="is a file"):
        ensure_writable_dir(tmp_path / "file", "--out")
    with pytest.raises(ConcordError, match="cannot write"):
        ensure_writable_dir(Path("/proc/concordctl-test/out"), "--out")  # not writable even for root
    assert ensure_writable_dir(tmp_path / "new" / "deeper", "--out") and not (tmp_path / "new").exists()


@pytest.mark.parametrize("command", ["zoo build", "zoo build /proc", "zoo import-human", "train", "train /proc",
                                     "crossplay", "report"])
def test_an_output_place_that_cannot_be_written_is_refused_before_the_work(work, command):
    (work / "file").write_text("a regular file\n")
    bad = "/proc/concordctl-test/out" if command.endswith("/proc") else "file/out"
    args = {
        "zoo build": ("zoo", "build", "--layout", LAYOUT, "--scripted", "--out", f"{bad}/z.h5"),
        "zoo import-human": ("zoo", "import-human", "--layout", LAYOUT, "--zoo", f"{bad}/z.h5"),
        "train": ("train", "--stream", "tiny.yaml", "--out", bad, "--quiet"),
        "crossplay": ("zoo", "crossplay", "--zoo", "zoo.h5", "--ids", f"{LAYOUT}/mover/final", "--episodes", "1",
                      "--out-dir", bad),
        "report": ("report", "--runs", "nothing*", "--out", bad),
    }[command.split()[0] if command.split()[0] != "zoo" else " ".join(command.split()[:2])]
    before = snapshot(work)
    refused(cli(*args, cwd=work), bad)
    assert snapshot(work) == before


def test_a_zoo_reached_through_a_symlink_lists_even_with_free_form_provenance(base, tmp_path):
    """A symbolic link to a zoo elsewhere is read through; a trajectory set whose (free-form)
    provenance has no 'transitions' and policies without statistics list without a crash."""
    (tmp_path / "z.h5").symlink_to(base / "zoo.h5")
    proc = cli("zoo", "list", "--zoo", "z.h5", cwd=tmp_path)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "human/t" in proc.stdout and MLP_ID in proc.stdout


def test_eval_refuses_a_run_whose_eval_place_is_a_file_before_evaluating(trained, tmp_path):
    d = _run_copy(trained, tmp_path)
    (d / "run" / "eval").write_text("a regular file\n")
    before = snapshot(d)
    refused(cli("eval", "matrix", "--run", "run", cwd=d), "run/eval")
    assert snapshot(d) == before


def test_resume_refuses_a_curve_line_that_is_not_a_record(trained, tmp_path):
    d = _run_copy(trained, tmp_path)
    with (d / "run" / "curves.jsonl").open("a") as f:
        f.write('[1, 2]\n{"stage": 2, "cut by a ki')
    before = snapshot(d)
    refused(cli("train", "--stream", "tiny.yaml", "--algo", "concord", "--out", "run", "--resume", "--quiet", cwd=d),
            "curves.jsonl")
    assert snapshot(d) == before


def test_a_spec_whose_zoo_is_a_folder_says_so(tmp_path):
    from concordctl.errors import ConcordError
    from concordctl.streams import load_stream

    (tmp_path / "zdir").mkdir()
    spec = tmp_path / "t.yaml"
    spec.write_text("name: t\nenv: {family: overcooked, layout: cramped_room, horizon: 400}\n"
                    f"zoo: {tmp_path / 'zdir'}\nteammates: [cramped_room/script-onion/final]\nsteps_per_teammate: 1000\n")
    with pytest.raises(ConcordError, match=r"field 'zoo': .*zdir is a folder, not a zoo file"):
        load_stream(str(spec))
