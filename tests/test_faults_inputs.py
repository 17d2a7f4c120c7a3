"""Bad input and exits (issue #19, "Inputs and exits" in docs/reliability.md): each case is run as
the user would run it, ``python -m concordctl.cli.main ...`` in a subprocess, and must give exit
code 2 (130 for an interrupt), exactly one ``error:`` line on stderr, no traceback, and leave every
file that was there before byte-identical."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from concordctl.errors import ConcordError
from test_report import concord_P, write_run

LAYOUT_YAML = """name: tiny_room
grid:
  - XXPXX
  - O1  O
  - X  2X
  - XDXSX
orders: [[onion, onion, onion]]
"""
LAYOUT_DICT = ("{'grid': '''XXPXX\n                O1  O\n                X  2X\n                XDXSX''', "
               "'start_all_orders': [{'ingredients': ['onion', 'onion', 'onion']}]}")


def cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=env)


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def one_error(p: subprocess.CompletedProcess, *needles: str, code: int = 2) -> str:
    """The one ``error:`` line of a failed command, after checking the exit code and the rest."""
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr + p.stdout, p.stderr
    errors = [line for line in p.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, p.stderr
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])
    return errors[0]


@pytest.fixture(scope="module")
def tiny_zoo(tmp_path_factory) -> Path:
    """A zoo of two scripted teammates and a tiny stream spec over it (as tests/test_learners.py)."""
    from test_learners import TINY_LEARNER, _policy

    from concordctl.teammates.store import ZooWriter

    d = tmp_path_factory.mktemp("zoo")
    with ZooWriter(d / "cramped_room.h5") as w:
        w.put(_policy("cramped_room", "mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_policy("cramped_room", "sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
    spec = {"name": "tiny", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
            "zoo": str(d / "cramped_room.h5"),
            "teammates": ["cramped_room/mover/final", "cramped_room/sitter/final"],
            "steps_per_teammate": 160, "eval": {"test_episodes": 2, "recognition_episodes": 2},
            "learner": dict(TINY_LEARNER)}
    (d / "tiny.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return d


@pytest.fixture(scope="module")
def trained_run(tiny_zoo, tmp_path_factory) -> Path:
    """A finished Vanilla run of the tiny stream (copied by the tests that damage it)."""
    run = tmp_path_factory.mktemp("trained") / "run"
    p = cli("train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet")
    assert p.returncode == 0, p.stderr
    return run


def copy_run(trained_run: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(trained_run, tmp_path / "run"))


def spec_text(tiny_zoo: Path, **changes) -> str:
    spec = yaml.safe_load((tiny_zoo / "tiny.yaml").read_text())
    spec.update(changes)
    return yaml.safe_dump(spec, sort_keys=False)


# ----------------------------------------------------------------------------------------------
# A / J: non-UTF-8 files, through the one reader (concordctl.fileio.read_text)
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, body", [("bad.yaml", LAYOUT_YAML.encode()), ("bad.layout", LAYOUT_DICT.encode())])
def test_non_utf8_layout_file_names_the_file_and_the_byte_offset(tmp_path, name, body):
    f = tmp_path / name
    data = body.replace(b"XDXSX", b"XDX\xffX")
    f.write_bytes(data)
    before = snapshot(tmp_path)
    offset = data.index(b"\xff")
    line = one_error(cli("env", "show", str(f)), str(f), f"offset {offset}", "0xff", "UTF-8")
    assert "UnicodeDecodeError" not in line
    assert snapshot(tmp_path) == before


def test_non_utf8_stream_spec_names_the_file_and_the_byte_offset(tiny_zoo, tmp_path):
    f = tmp_path / "spec.yaml"
    data = spec_text(tiny_zoo).encode().replace(b"name: tiny", b"name: tiny\ndescription: caf\xe9")
    f.write_bytes(data)
    offset = data.index(b"\xe9")
    one_error(cli("train", "--stream", str(f), "--out", str(tmp_path / "run"), "--quiet"), str(f), f"offset {offset}")
    assert not (tmp_path / "run").exists()


def test_report_on_non_utf8_curves_names_the_file(tmp_path):
    run = write_run(tmp_path, "concord", 0, concord_P(0))
    curves = run / "curves.jsonl"
    data = curves.read_bytes()
    curves.write_bytes(data[:40] + b"\xc3\x28" + data[40:])
    before = snapshot(tmp_path)
    one_error(cli("report", "--runs", str(tmp_path / "toy__*"), "--out", str(tmp_path / "rep")),
              str(curves), "offset 40")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("name", ["config.json", "state.json"])
def test_non_utf8_run_records_name_the_file(tiny_zoo, trained_run, tmp_path, name):
    run = copy_run(trained_run, tmp_path)
    f = run / name
    f.write_bytes(f.read_bytes().replace(b"{", b"{\xff", 1))
    before = snapshot(tmp_path)
    one_error(cli("train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run),
                  "--quiet", "--resume"), str(f), "offset 1")
    if name == "config.json":  # eval matrix reads the config, not the progress record
        one_error(cli("eval", "matrix", "--run", str(run)), str(f), "offset 1")
    assert snapshot(tmp_path) == before


def test_every_text_reader_goes_through_the_one_helper():
    """No module reads text or YAML by itself (fileio.read_text / read_yaml name the file and offset)."""
    import re

    root = Path(__file__).resolve().parents[1] / "concordctl"
    offenders = []
    for f in root.rglob("*.py"):
        if f.name == "fileio.py":
            continue
        for n, line in enumerate(f.read_text().splitlines(), 1):
            if re.search(r"(?<!fileio)\.read_text\((?!errors=)|yaml\.(safe_)?load\(|json\.load\(", line):
                offenders.append(f"{f.relative_to(root)}:{n}: {line.strip()}")
    allowed = {"teammates/store.py"}  # its lock file holds a pid (the zoo store's own reader, issue #19 C-F)
    assert [o for o in offenders if o.split(":")[0] not in allowed] == []


# ----------------------------------------------------------------------------------------------
# I: a YAML alias bomb, refused while loading by the one YAML loader
# ----------------------------------------------------------------------------------------------

def _bomb(indent: str = "  ") -> str:
    lines = [f"{indent}a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, 9):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        lines.append(f"{indent}{cur}: &{cur} [" + ", ".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def test_alias_bomb_in_a_specs_learner_block_is_refused_while_loading(tiny_zoo, tmp_path):
    f = tmp_path / "bomb.yaml"
    text = spec_text(tiny_zoo, learner=None).replace("learner: null\n", "learner:\n" + _bomb())
    assert len(text.splitlines()) < 40
    f.write_text(text)
    p = cli("train", "--stream", str(f), "--out", str(tmp_path / "run"), "--quiet", timeout=60)
    one_error(p, str(f), "alias")
    assert not (tmp_path / "run").exists()


def test_alias_bomb_in_a_layout_file_is_refused(tmp_path):
    f = tmp_path / "bomb.yaml"
    f.write_text(LAYOUT_YAML + "source:\n" + _bomb())
    one_error(cli("env", "show", str(f)), str(f), "alias")


def test_yaml_loader_refuses_bombs_and_recursion_but_keeps_small_aliases(tmp_path):
    from concordctl.fileio import read_yaml

    f = tmp_path / "x.yaml"
    f.write_text("x: &x {k: 1}\ny: {<<: *x, j: 2}\nz: [*x, *x]\n")
    assert read_yaml(f) == {"x": {"k": 1}, "y": {"k": 1, "j": 2}, "z": [{"k": 1}, {"k": 1}]}
    for text in (_bomb(""), "a: &a [*a]\n", "a: &a {k: *a}\n"):
        f.write_text(text)
        with pytest.raises(ConcordError, match=str(f)):
            read_yaml(f)


# ----------------------------------------------------------------------------------------------
# L: exit codes reach the shell; Ctrl-C exits 130 with one line on what was kept
# ----------------------------------------------------------------------------------------------

def _start(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    return subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=env)


def _wait_for(check, proc: subprocess.Popen, limit: float = 120) -> None:
    deadline = time.monotonic() + limit
    while not check():
        assert proc.poll() is None, proc.communicate()
        if time.monotonic() >= deadline:
            _kill(proc)  # a command left running would load the machine for the rest of the suite
            raise AssertionError("the command never got there")
        time.sleep(0.05)


def _kill(proc: subprocess.Popen) -> str:
    """Stop a command the test gave up on; its stderr."""
    proc.kill()
    return proc.communicate()[1]


def _interrupt(proc: subprocess.Popen) -> tuple[str, str]:
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"still running 120 s after Ctrl-C; stderr: {_kill(proc)[-2000:]}") from None
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("interrupted:")]
    assert len(lines) == 1, err
    return out, lines[0]


def test_ctrl_c_during_env_bench_exits_130_with_one_line():
    proc = _start("env", "bench", "--layout", "cramped_room", "--num-envs", "64", "--steps", "1000000",
                  "--repeats", "50")
    time.sleep(8)  # the engine is stepping by then, even on a loaded machine (bench writes nothing to poll)
    _, line = _interrupt(proc)
    assert "env bench" in line and "nothing was lost" in line


def test_ctrl_c_during_train_keeps_the_finished_teammate_and_says_how_to_resume(tiny_zoo, tmp_path):
    run = tmp_path / "run"
    args = ["train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet",
            "--steps-per-teammate", "1600"]
    proc = _start(*args)

    def first_teammate_done() -> bool:
        try:
            return json.loads((run / "state.json").read_text())["finished_tasks"] == 1
        except (OSError, ValueError):
            return False

    _wait_for(first_teammate_done, proc)
    _, line = _interrupt(proc)
    assert "kept the checkpoints of the 1 finished teammate(s) of 2" in line, line
    assert (run / "checkpoints" / "task-01" / "weights.npz").exists()
    resume = line.split("`")[1].split()
    assert resume[:2] == ["concordctl", "train"] and resume[-1] == "--resume"
    p = cli(*resume[1:], "--quiet")
    assert p.returncode == 0, p.stderr
    assert json.loads((run / "state.json").read_text())["finished_tasks"] == 2


def test_ctrl_c_before_the_first_teammate_finished_says_so(tiny_zoo, tmp_path):
    run = tmp_path / "run"
    proc = _start("train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run),
                  "--steps-per-teammate", "1M")

    def progressing() -> bool:
        f = run / "curves.jsonl"
        return f.exists() and f.read_text().count("\n") >= 1

    _wait_for(progressing, proc)
    _, line = _interrupt(proc)
    assert "no teammate of 2 had finished" in line and "--resume" in line, line


def test_a_commands_exit_code_reaches_the_shell(tmp_path):
    """A command raising typer.Exit(3) exits 3 (typer without standalone mode returns the code)."""
    code = ("import sys, typer\n"
            "from concordctl.cli import main as m\n"
            "def fails():\n    raise typer.Exit(3)\n"
            "m.app.command('fails')(fails)\n"
            "sys.argv = ['concordctl', 'fails']\n"
            "m.main()\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 3, p.stderr


@pytest.mark.slow
def test_replay_human_mismatch_exits_1():
    p = cli("env", "replay-human", "--layout", "cramped_room", "--split", "test", "--cook-time-cap", "1", "--json",
            timeout=600)
    assert p.returncode == 1, p.stderr
    assert json.loads(p.stdout)["test"]["cramped_room"]["first_mismatch"]


# ----------------------------------------------------------------------------------------------
# usage errors: one error: line with the help hint folded in, exit 2
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, needles", [
    (["env", "bench", "--num-envs", "0"], ["--num-envs 0:", "greater than or equal to 1",
                                           "(see concordctl env bench --help)"]),
    (["env", "bench", "--num-envs=abc"], ["--num-envs abc:", "integer"]),
    (["env", "bench", "--no-such-option"], ["No such option: --no-such-option", "(see concordctl env bench --help)"]),
    (["train"], ["Missing option '--stream'", "(see concordctl train --help)"]),
    (["env", "show"], ["Missing argument", "(see concordctl env show --help)"]),
    (["env", "show", "a", "b"], ["unexpected extra argument"]),
    (["eval", "matrix", "--run", "x", "--epsilon", "2"], ["--epsilon 2:", "less than or equal to 1"]),
    (["no-such-command"], ["No such command"]),
])
def test_usage_errors_are_one_error_line(tmp_path, args, needles):
    (tmp_path / "keep.txt").write_text("kept")
    before = snapshot(tmp_path)
    p = cli(*args, cwd=tmp_path)
    one_error(p, *needles)
    assert [line for line in p.stderr.splitlines() if line.strip()] == [p.stderr.strip()]
    assert "Usage:" not in p.stderr and "Try '" not in p.stderr
    assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------------------------
# G: learner settings out of range, refused when the config is resolved (nothing written)
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("setting, shown, allowed", [
    ("lr_actor=-1", "-1.0", "a number in (0, 1]"), ("lr_actor=nan", "nan", "a number in (0, 1]"),
    ("lr_actor=inf", "inf", "a number in (0, 1]"),
    ("buffer_episodes=1000000000000", "1000000000000", "an integer from 1 to 100,000"),
])
def test_out_of_range_set_is_refused_before_anything_is_written(tiny_zoo, tmp_path, setting, shown, allowed):
    run = tmp_path / "run"
    p = cli("train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet",
            "--set", setting)
    key = setting.split("=")[0]
    one_error(p, "--set", f"learner setting '{key}'", f"got {shown}", allowed)
    assert not run.exists()


@pytest.mark.parametrize("value, shown", [(-1, "-1"), ("nan", "nan")])
def test_out_of_range_learner_setting_in_a_spec_names_the_file_and_field(tiny_zoo, tmp_path, value, shown):
    spec = yaml.safe_load((tiny_zoo / "tiny.yaml").read_text())
    spec["learner"]["lr_actor"] = value
    f = tmp_path / "spec.yaml"
    f.write_text(yaml.safe_dump(spec))
    run = tmp_path / "run"
    one_error(cli("train", "--stream", str(f), "--out", str(run), "--quiet"),
              str(f), "field 'learner'", "'lr_actor'", shown, "(0, 1]")
    assert not run.exists()


def test_out_of_range_set_on_resume_leaves_the_run_as_it_was(tiny_zoo, trained_run, tmp_path):
    run = copy_run(trained_run, tmp_path)
    base = ["train", "--stream", str(tiny_zoo / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet"]
    before = snapshot(tmp_path)
    one_error(cli(*base, "--resume", "--set", "lr_critic=-0.5"), "'lr_critic'", "-0.5")
    assert snapshot(tmp_path) == before


def test_every_numeric_learner_setting_has_a_range():
    from dataclasses import fields

    from concordctl.learners.config import RANGES, LearnerConfig

    cfg = LearnerConfig()
    numeric = {f.name for f in fields(cfg) if type(getattr(cfg, f.name)) in (int, float)}
    assert numeric == set(RANGES)
    cfg.validate("defaults")  # the defaults lie in their ranges


# ----------------------------------------------------------------------------------------------
# step counts: integers, never through a float, at most 10^9
# ----------------------------------------------------------------------------------------------

def test_step_counts_are_parsed_as_integers():
    from concordctl.learners.budget import MAX_STEPS, parse_steps

    assert parse_steps("4.1M") == 4_100_000  # 4.1 * 1e6 is 4099999.9999999995 in floats
    assert parse_steps("0.123456789G") == 123_456_789
    assert parse_steps("200_000") == parse_steps("200k") == 200_000
    assert parse_steps(MAX_STEPS) == MAX_STEPS
    for bad in ("1e30", 1e30, "99999999999999999999", MAX_STEPS + 1, "2G", "1.5", "-5M", "0", float("nan")):
        with pytest.raises(ValueError):
            parse_steps(bad)


@pytest.mark.parametrize("steps, needles", [
    ("1e30", ["--steps-per-teammate", "'1e30'", "not a step count"]),
    ("99999999999999999999", ["--steps-per-teammate", "more than the most allowed, 1,000,000,000"]),
    ("5G", ["--steps-per-teammate", "5,000,000,000"]),
])
def test_bad_steps_per_teammate_option_is_one_error(tiny_zoo, tmp_path, steps, needles):
    run = tmp_path / "run"
    one_error(cli("train", "--stream", str(tiny_zoo / "tiny.yaml"), "--out", str(run), "--quiet",
                  "--steps-per-teammate", steps), *needles)
    assert not run.exists()


@pytest.mark.parametrize("value", ["1e30", 1e30])
def test_bad_steps_per_teammate_in_a_spec_names_the_file_and_field(tiny_zoo, tmp_path, value):
    f = tmp_path / "spec.yaml"
    f.write_text(spec_text(tiny_zoo, steps_per_teammate=value))
    one_error(cli("train", "--stream", str(f), "--out", str(tmp_path / "run"), "--quiet"),
              str(f), "field 'steps_per_teammate'")
    assert not (tmp_path / "run").exists()


# ----------------------------------------------------------------------------------------------
# bounded text fields and file sizes
# ----------------------------------------------------------------------------------------------

def test_a_long_description_is_refused_naming_the_field(tiny_zoo, tmp_path):
    f = tmp_path / "spec.yaml"
    f.write_text(spec_text(tiny_zoo, description="x" * 20_000))
    one_error(cli("train", "--stream", str(f), "--out", str(tmp_path / "run"), "--quiet"),
              str(f), "field 'description'", "20,000 characters", "at most 10,000")
    assert not (tmp_path / "run").exists()


def test_a_long_label_deep_in_the_spec_is_refused_naming_its_path(tmp_path):
    from concordctl.streams import StreamError, load_stream

    f = tmp_path / "spec.yaml"
    f.write_text(yaml.safe_dump({"env": {"layout": "cramped_room"}, "steps_per_teammate": 100,
                                 "teammates": ["a/b/final", {"id": "a/c/final", "label": "y" * 10_001}]}))
    with pytest.raises(StreamError, match=r"field 'teammates\[1\]\.label': a text of 10,001 characters"):
        load_stream(f, resolve=False)


@pytest.mark.parametrize("what", ["spec", "layout"])
def test_a_huge_spec_or_layout_file_is_refused_before_parsing(tiny_zoo, tmp_path, what):
    f = tmp_path / "big.yaml"
    base = spec_text(tiny_zoo) if what == "spec" else LAYOUT_YAML
    f.write_text(base + "# " + "z" * (2 << 20) + "\n")  # 2 MiB of comment: valid YAML, but not a spec
    args = ["train", "--stream", str(f), "--out", str(tmp_path / "run"), "--quiet"] if what == "spec" \
        else ["env", "show", str(f)]
    one_error(cli(*args), str(f), "too large", "1,048,576 bytes")


# ----------------------------------------------------------------------------------------------
# O: zoo build --layout path/to/file.layout, and a stream over that file's layout
# ----------------------------------------------------------------------------------------------

def test_zoo_build_on_a_layout_file_and_a_stream_over_it(tmp_path):
    lay = tmp_path / "layouts" / "ok.layout"
    lay.parent.mkdir()
    lay.write_text(LAYOUT_DICT)
    p = cli("zoo", "build", "--layout", str(lay), "--scripted", cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    zoo = tmp_path / "zoo" / "ok.h5"  # the default zoo of the file's layout (named by the file)
    listing = json.loads(cli("zoo", "list", "--zoo", str(zoo), "--json", cwd=tmp_path).stdout)
    assert {r["id"] for r in listing} == {"ok/script-onion", "ok/script-dish", "ok/script-all"}
    assert {r["layout"] for r in listing} == {"ok"}
    spec = {"name": "ok_stream", "env": {"layout": "layouts/ok.layout", "horizon": 20},  # no zoo: zoo/ok.h5
            "teammates": ["ok/script-onion", "ok/script-dish"], "steps_per_teammate": 80,
            "eval": {"test_episodes": 2, "recognition_episodes": 1},
            "learner": {"batch_episodes": 4, "minibatches": 2, "critic_hidden": 32, "buffer_episodes": 16,
                        "threads": 1, "rollout_batches": 1}}
    (tmp_path / "ok.yaml").write_text(yaml.safe_dump(spec))
    p = cli("train", "--stream", "ok.yaml", "--algo", "vanilla", "--out", "run", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["stream"]["env"] == {"family": "overcooked", "layout": "ok", "horizon": 20,
                                       "layout_file": "layouts/ok.layout"}
    p = cli("eval", "matrix", "--run", "run", "--json", cwd=tmp_path)  # a new process reads the file again
    assert p.returncode == 0, p.stderr


def test_a_layout_file_cannot_take_a_built_in_layouts_name(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text(LAYOUT_YAML.replace("name: tiny_room", "name: cramped_room"))
    one_error(cli("zoo", "build", "--layout", str(f), "--scripted", cwd=tmp_path), str(f), "field 'name'",
              "built-in layout")
    assert not (tmp_path / "zoo").exists()
