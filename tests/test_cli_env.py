"""``concordctl env``, run as a real subprocess so that exit codes and streams are the user's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BUILTIN = {"coordination_ring", "asymmetric_advantages", "cramped_room", "forced_coordination",
           "counter_circuit", "many_orders", "open_asymmetric_advantages", "asymmetric_advantages_s8"}
ALIASES = {"random1": "coordination_ring", "unident_s": "asymmetric_advantages", "random0": "forced_coordination",
           "random3": "counter_circuit", "unident_open": "open_asymmetric_advantages",
           "unident_s8": "asymmetric_advantages_s8"}
RANDOM1 = ["XXXPX", "X 1 P", "D2X X", "O   X", "XOSXX"]  # FACTS 1.3

USER_YAML = """name: user_kitchen
grid:
  - "XXPXX"
  - "O1 2O"
  - "X   X"
  - "XDXSX"
orders:
  - [onion, onion, onion]
"""
# the same, with floor on the outer ring at row 3, column 1
BAD_YAML = USER_YAML.replace('"X   X"', '"    X"')


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_main_module_has_a_main_guard():
    src = (Path(__import__("concordctl.cli.main", fromlist=["main"]).__file__)).read_text()
    assert 'if __name__ == "__main__":' in src


def test_env_list_json():
    r = cli("env", "list", "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert isinstance(data, list) and len(data) == 12  # 8 Overcooked layouts and 4 combat maps
    assert {d["family"] for d in data} == {"overcooked", "combat"}
    data = [d for d in data if d["family"] == "overcooked"]
    assert len(data) == 8
    by_name = {d["name"]: d for d in data}
    assert set(by_name) == BUILTIN
    for alias, name in ALIASES.items():
        assert alias in by_name[name]["aliases"]
    assert sum(len(d["aliases"]) for d in data) == len(ALIASES)
    ring = by_name["coordination_ring"]
    assert (ring["width"], ring["height"]) == (5, 5)
    assert ring["orders"] == [["onion", "onion", "onion"]]
    assert len(by_name["many_orders"]["orders"]) == 3


def test_env_list_table():
    r = cli("env", "list")
    assert r.returncode == 0, r.stderr
    for name in ("coordination_ring", "cramped_room", "many_orders"):
        assert name in r.stdout


def test_env_show_alias_prints_the_grid():
    r = cli("env", "show", "random1")
    assert r.returncode == 0, r.stderr
    lines = [line.rstrip() for line in r.stdout.splitlines()]
    assert "coordination_ring" in r.stdout and "random1" in r.stdout
    # each tile is drawn as " c ": the rows appear in order, one per line
    drawn = ["".join(f" {c} " for c in row).rstrip() for row in RANDOM1]
    idx = [lines.index(row) for row in drawn]
    assert idx == sorted(idx) and idx == list(range(idx[0], idx[0] + 5))
    assert "20 points" in r.stdout


def test_env_show_user_file(tmp_path):
    p = tmp_path / "kitchen.yaml"
    p.write_text(USER_YAML)
    r = cli("env", "show", str(p))
    assert r.returncode == 0, r.stderr
    assert "user_kitchen" in r.stdout
    assert " X  X  P  X  X" in r.stdout


def _assert_one_line_error(r: subprocess.CompletedProcess, *needles: str):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


@pytest.mark.parametrize("folder", ["plain", "[draft]"])
def test_env_show_bad_file_is_one_line_with_file_row_and_column(tmp_path, folder):
    # a folder name in square brackets is part of the path, not console markup
    d = tmp_path / folder
    d.mkdir()
    p = d / "bad.yaml"
    p.write_text(BAD_YAML)
    r = cli("env", "show", str(p))
    _assert_one_line_error(r, str(p), "row 3, column 1")


def test_env_show_prints_the_layout_name_verbatim(tmp_path):
    p = tmp_path / "kitchen.yaml"
    p.write_text(USER_YAML.replace("name: user_kitchen", 'name: "user_kitchen [draft]"'))
    r = cli("env", "show", str(p))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("user_kitchen [draft] (5x4")


def test_env_show_unknown_layout():
    r = cli("env", "show", "nosuchlayout")
    _assert_one_line_error(r, "nosuchlayout", "coordination_ring", "cramped_room")


def test_env_show_missing_file(tmp_path):
    p = tmp_path / "absent.yaml"
    r = cli("env", "show", str(p))
    _assert_one_line_error(r, str(p), "not found")


@pytest.mark.parametrize("args,needle", [
    (("env", "bench", "--num-envs", "0"), "--num-envs"),   # out of range (min=1)
    (("env", "show"), "layout"),                           # missing argument
    (("env", "nosuchcmd"), "nosuchcmd"),                   # unknown command
], ids=["bad_value", "missing_argument", "unknown_command"])
def test_usage_errors_are_a_message_and_exit_code_2(args, needle):
    r = cli(*args)
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 2  # click's exit code for usage errors
    assert needle.lower() in r.stderr.lower()


def test_no_arguments_prints_help_without_traceback():
    r = cli()
    assert "Traceback" not in r.stderr, r.stderr
    assert "Usage" in r.stdout + r.stderr
    assert r.returncode in (0, 2)  # click < 8.2 exits 0 here, newer clicks 2


def _bench(*extra: str) -> dict:
    r = cli("env", "bench", "--num-envs", "8", "--steps", "5", "--reference-steps", "20", "--repeats", "2", "--json", *extra)
    assert r.returncode == 0, r.stderr
    out = r.stdout.strip()
    assert len(out.splitlines()) == 1, out
    result = json.loads(out)
    assert isinstance(result, dict)
    return result


def test_env_bench_json():
    result = _bench()
    assert set(result) == {"layout", "num_envs", "engine_steps_per_s", "reference_steps_per_s", "ratio"}
    assert result["layout"] == "coordination_ring"
    assert result["num_envs"] == 8
    assert result["engine_steps_per_s"] > 0 and result["reference_steps_per_s"] > 0 and result["ratio"] > 0
    assert result["ratio"] == pytest.approx(result["engine_steps_per_s"] / result["reference_steps_per_s"], rel=1e-9)


def test_env_bench_on_a_user_yaml_file(tmp_path):
    p = tmp_path / "kitchen.yaml"
    p.write_text(USER_YAML)
    result = _bench("--layout", str(p))
    assert result["layout"] == "user_kitchen"
    assert result["ratio"] == pytest.approx(result["engine_steps_per_s"] / result["reference_steps_per_s"], rel=1e-9)


def test_env_bench_alias_and_tomato_layout():
    assert _bench("--layout", "unident_open")["layout"] == "open_asymmetric_advantages"


def test_version():
    r = cli("--version")
    assert r.returncode == 0
    assert r.stdout.startswith("concordctl ")
