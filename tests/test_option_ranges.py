"""Every numeric option has a range: a huge, negative or non-finite value is refused before any work
(exit code 2, no traceback), run as the user runs it, in a subprocess."""

from __future__ import annotations

import subprocess
import sys

import pytest

from concordctl.cli import limits

HUGE = "1000000000"
TOO_BIG_SEED = "99999999999999999999"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          timeout=120)


# (arguments, the option the error must name)
CASES = [
    (["env", "bench", "--num-envs", HUGE], "--num-envs"),
    (["env", "bench", "--steps", HUGE], "--steps"),
    (["env", "bench", "--reference-steps", HUGE], "--reference-steps"),
    (["env", "bench", "--repeats", HUGE], "--repeats"),
    (["env", "bench", "--seed", "-5"], "--seed"),
    (["env", "replay-human", "--cook-time-cap", "-1"], "--cook-time-cap"),
    (["eval", "matrix", "--run", "nowhere", "--episodes", HUGE], "--episodes"),
    (["eval", "matrix", "--run", "nowhere", "--recognition-episodes", HUGE], "--recognition-episodes"),
    (["eval", "matrix", "--run", "nowhere", "--seed", TOO_BIG_SEED], "--seed"),
    (["eval", "matrix", "--run", "nowhere", "--epsilon", "nan"], "--epsilon"),
    (["train", "--stream", "quickstart", "--seed", "-5"], "--seed"),
    (["train", "--stream", "quickstart", "--seed", TOO_BIG_SEED], "--seed"),
    (["train", "--stream", "quickstart", "--threads", HUGE], "--threads"),
    (["quickstart", "--seeds", HUGE], "--seeds"),
    (["quickstart", "--jobs", "-1"], "--jobs"),
    (["zoo", "build", "--layout", "cramped_room", "--mep", HUGE], "--mep"),
    (["zoo", "build", "--layout", "cramped_room", "--hsp", HUGE], "--hsp"),
    (["zoo", "build", "--layout", "cramped_room", "--hsp", "1", "--hsp-candidates", HUGE], "--hsp-candidates"),
    (["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--alpha", "inf"], "--alpha"),
    (["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--alpha", "-1"], "--alpha"),
    (["zoo", "build", "--layout", "cramped_room", "--scripted", "--seed", "-5"], "--seed"),
    (["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--jobs", "3"], "--jobs"),
    (["zoo", "build", "--layout", "cramped_room", "--mep", "2", "--threads", "0"], "--threads"),
    (["zoo", "bench", "--members", HUGE], "--members"),
    (["zoo", "bench", "--updates", HUGE], "--updates"),
    (["zoo", "build-combat", "--map", "3m", "--eval-episodes", HUGE], "--eval-episodes"),
    (["zoo", "build-combat", "--map", "3m", "--final-episodes", HUGE], "--final-episodes"),
    (["zoo", "build-combat", "--map", "3m", "--seed", TOO_BIG_SEED], "--seed"),
    (["zoo", "import", "x.pt", "--format", "hsp-ractor", "--layout", "random1", "--episodes", HUGE], "--episodes"),
    (["zoo", "import-human", "--layout", "random1", "--cook-time-cap", "0"], "--cook-time-cap"),
    (["zoo", "crossplay", "--episodes", HUGE], "--episodes"),
    (["zoo", "diversity", "--episodes", HUGE], "--episodes"),
    (["zoo", "diversity", "--seed", "-5"], "--seed"),
]


@pytest.mark.parametrize("args,option", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_out_of_range_number_is_a_usage_error(args, option):
    r = cli(*args)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    assert option in r.stderr


@pytest.mark.parametrize("text", ["1e30", "99999999999999999999999", "20000000000"])
def test_huge_step_counts_are_refused(text):
    r = cli("train", "--stream", "quickstart", "--steps-per-teammate", text)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert "--steps-per-teammate" in r.stderr


def test_huge_zoo_budget_is_refused_before_any_work(tmp_path):
    out = tmp_path / "z.h5"
    r = cli("zoo", "build", "--layout", "cramped_room", "--mep", "1", "--budget", "1e30", "--out", str(out))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "--budget" in r.stderr
    assert not out.exists()


def test_largest_seed_is_accepted_where_it_is_used():
    """The upper bound itself works end to end: the largest seed seeds numpy and torch."""
    import numpy as np
    import torch

    np.random.default_rng(limits.SEED_MAX + 1000 * 64)  # seeds are offset per member / task
    torch.Generator().manual_seed(limits.SEED_MAX + 1000 * 64)


def test_crossplay_refuses_a_batch_beyond_the_envs_limit(tmp_path, monkeypatch):
    """--episodes within its range can still ask for too many games with many members: one error,
    nothing written."""
    from typer.testing import CliRunner

    from concordctl.cli.main import app
    from concordctl.errors import ConcordError

    r = cli("zoo", "build", "--layout", "cramped_room", "--scripted", "--out", str(tmp_path / "z.h5"))
    assert r.returncode == 0, r.stderr
    monkeypatch.setitem(limits.ENVS, "max", 3 * 3 * 4 - 1)  # 3 scripted members: 4 episodes a pair is one too many
    res = CliRunner().invoke(app, ["zoo", "crossplay", "--zoo", str(tmp_path / "z.h5"), "--episodes", "4",
                                   "--out-dir", str(tmp_path / "cp")])
    assert isinstance(res.exception, ConcordError), res.output
    assert "--episodes" in str(res.exception)
    assert not (tmp_path / "cp").exists()
