"""Human proxies in streams: ``eval.extra`` (``human``: the layout's h-proxy as an extra row of
``eval matrix``, the default on the human-data layouts) and the built-in streams of real people
(``stream_specs/humans_*.yaml``).

What is checked: ``eval.extra`` parses (a list or one string), round-trips through ``to_dict``
only when given, and bad values give one error naming ``eval.extra``; ``human`` on a layout
without human data is refused; ``extra_teammates`` names the h-proxy (required when the spec
says so, left out by default where the zoo lacks it); ``eval matrix`` of a trained tiny run adds
the h-proxy row; the humans_* specs validate and name 4-8 group proxies of their layout.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.errors import ConcordError
from concordctl.streams import EvalSpec, StreamError, from_dict, load_stream, to_dict
from concordctl.streams.spec import extra_teammates
from concordctl.teammates.play import CARROLL_RULES
from concordctl.teammates.policies import CategoricalPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord, ZooWriter

from conftest import TINY_LEARNER  # noqa: E402  (the learners' settings for tiny test runs)


def _policy(name: str, logits, kind: str = "scripted", play=None) -> PolicyRecord:
    import torch

    net = CategoricalPolicy(logits=torch.tensor(logits))
    prov = {"kind": kind, "layout": "cramped_room", "checkpoint": "final"}
    if play:
        prov["play"] = play
    return PolicyRecord(id=f"cramped_room/{name}/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance=prov)


def _spec(zoo: Path, extra=None, layout: str = "cramped_room") -> dict:
    ev = {"test_episodes": 2, "recognition_episodes": 2}
    if extra is not None:
        ev["extra"] = extra
    return {"name": "tiny", "env": {"family": "overcooked", "layout": layout, "horizon": 20}, "zoo": str(zoo),
            "teammates": [f"{layout}/mover/final", f"{layout}/sitter/final"], "steps_per_teammate": 160,
            "eval": ev, "learner": TINY_LEARNER}


def _write(tmp_path: Path, spec: dict, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(spec))
    return p


@pytest.mark.parametrize("raw, want", [(["human"], ("human",)), ("human", ("human",)), ([], ()),
                                       (["cramped_room/x/final", "human", "human"], ("cramped_room/x/final", "human"))])
def test_eval_extra_parses_and_round_trips(tmp_path, raw, want):
    spec = load_stream(_write(tmp_path, _spec(tmp_path / "z.h5", raw)), resolve=False)
    assert spec.eval.extra == want
    again = from_dict(json.loads(json.dumps(to_dict(spec))))
    assert again.eval == spec.eval


def test_eval_extra_default_and_its_record(tmp_path):
    spec = load_stream(_write(tmp_path, _spec(tmp_path / "z.h5")), resolve=False)
    assert spec.eval.extra is None and "extra" not in to_dict(spec)["eval"]  # old run records stay the same
    assert extra_teammates(spec) == (["cramped_room/h-proxy/final"], False)
    named = load_stream(_write(tmp_path, _spec(tmp_path / "z.h5", ["human"])), resolve=False)
    assert extra_teammates(named) == (["cramped_room/h-proxy/final"], True)
    other = load_stream(_write(tmp_path, _spec(tmp_path / "z.h5", layout="many_orders")), resolve=False)
    assert extra_teammates(other) == ([], False)  # no human data: no default row


@pytest.mark.parametrize("raw, layout, text", [(["human"], "many_orders", "needs a layout of the 2019 human data"),
                                               ([3], "cramped_room", "expected a list of zoo ids"),
                                               ({"a": 1}, "cramped_room", "expected a list of zoo ids"),
                                               (["bad id!"], "cramped_room", "expected a zoo id")])
def test_eval_extra_errors_name_the_field(tmp_path, raw, layout, text):
    path = _write(tmp_path, _spec(tmp_path / "z.h5", raw, layout))
    with pytest.raises(StreamError) as exc:
        load_stream(path, resolve=False)
    msg = str(exc.value)
    assert str(path) in msg and "eval.extra" in msg and text in msg


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("human_extra")
    with ZooWriter(d / "cramped_room.h5") as w:
        w.put(_policy("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_policy("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
    with ZooWriter(d / "with_h.h5") as w:
        w.put(_policy("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_policy("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
        w.put(_policy("h-proxy", [0.0, 0.0, 0.0, 0.0, 2.0, 0.5], kind="bc", play=CARROLL_RULES.to_dict()))
    spec = _write(d, _spec(d / "with_h.h5", ["human"]), "tiny.yaml")
    r = CliRunner().invoke(app, ["train", "--stream", str(spec), "--algo", "vanilla", "--quiet", "--out", str(d / "run")])
    assert r.exit_code == 0, r.output
    return d


def _matrix(run: Path) -> dict:
    r = CliRunner().invoke(app, ["eval", "matrix", "--run", str(run), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


def test_eval_matrix_adds_the_h_proxy_row(tiny_run):
    m = _matrix(tiny_run / "run")
    assert m["extra"]["teammates"] == ["cramped_room/h-proxy/final"]
    assert len(m["extra"]["P"]) == 1 and len(m["extra"]["P"][0]) == 2 and "extra_skipped" not in m


def test_a_named_h_proxy_the_zoo_lacks_is_an_error_and_the_default_one_is_skipped(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run / "run", run)
    config = json.loads((run / "config.json").read_text())
    config["stream"]["zoo"] = str(tiny_run / "cramped_room.h5")  # a zoo without the h-proxy
    (run / "config.json").write_text(json.dumps(config))
    r = CliRunner().invoke(app, ["eval", "matrix", "--run", str(run), "--json"])
    assert isinstance(r.exception, ConcordError)  # cli/main.py prints it as one error line, exit 2
    assert "cramped_room/h-proxy/final" in str(r.exception) and "eval.extra" in str(r.exception)
    # the command that builds it, into the zoo the run reads (not the layout's default file)
    assert (f"concordctl zoo build --layout cramped_room --bc-human --budget default --out {tiny_run / 'cramped_room.h5'}"
            in str(r.exception))
    del config["stream"]["eval"]["extra"]  # the default: [human] where the zoo has it
    (run / "config.json").write_text(json.dumps(config))
    m = _matrix(run)
    assert "extra" not in m and m["extra_skipped"] == ["cramped_room/h-proxy/final"]


@pytest.mark.parametrize("layout", ["coordination_ring", "cramped_room"])
def test_the_streams_of_real_people_validate(layout):
    spec = load_stream(f"humans_{layout}", resolve=False)
    assert spec.env.layout == layout and spec.env.horizon == 400
    ids = [t.ids[0] for t in spec.tasks]
    assert 4 <= len(ids) <= 8 and ids == [f"{layout}/bc-g{k}/final" for k in range(len(ids))]
    assert spec.eval.extra == ("human",) and extra_teammates(spec) == ([f"{layout}/h-proxy/final"], True)
    assert f"--bc-human --bc-groups {len(ids)}" in spec.description
    assert spec.eval == EvalSpec(32, 2, 0.0, ("human",))


@pytest.mark.parametrize("layout, zoo", [("coordination_ring", "zoo/coordination_ring_humans.h5"),
                                         ("cramped_room", "zoo/cramped_room.h5")])
def test_a_fresh_clone_is_told_the_command_that_builds_a_human_streams_zoo(layout, zoo, monkeypatch, tmp_path):
    """The error a missing zoo or missing proxies give names the build that makes exactly the
    spec's teammates in the spec's zoo file (the description's command); coordination_ring's
    proxies go to a file of their own, so the reference zoo kept in the repository is not changed."""
    from concordctl.streams.spec import resolve
    from concordctl.zoo.families import get_family

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    spec = load_stream(f"humans_{layout}", resolve=False)
    assert str(spec.zoo) == zoo and Path(spec.zoo).resolve() != Path("zoo/coordination_ring.h5").resolve()
    want = f"concordctl zoo build --layout {layout} --bc-human --bc-groups 4 --budget default"
    want += " --out zoo/coordination_ring_humans.h5" if layout == "coordination_ring" else ""
    assert f"`{want}`" in get_family("overcooked").build_hint(spec)
    assert f"`{want}`" in " ".join(spec.description.split())
    # a zoo that lacks the proxies (the reference zoo), or no zoo file, read in place of the spec's: the same command
    with pytest.raises(StreamError) as err:
        resolve(spec, zoo_override="zoo/coordination_ring.h5" if layout == "coordination_ring" else tmp_path / "none.h5")
    assert want.split(" --out")[0] in str(err.value)


def test_fine_tuned_group_proxies_are_built_by_the_same_command(monkeypatch):
    """A spec naming the fine-tuned group proxies (bc-gp<k>) is told the --bc-groups build too."""
    from concordctl.zoo.families import get_family

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    spec = load_stream("humans_cramped_room", resolve=False)
    tasks = [dataclasses.replace(t, ids=[i.replace("/bc-g", "/bc-gp") for i in t.ids]) for t in spec.tasks]
    assert all("/bc-gp" in i for t in tasks for i in t.ids)
    hint = get_family("overcooked").build_hint(dataclasses.replace(spec, tasks=tasks))
    assert "--bc-human --bc-groups 4 --budget default" in hint


def test_the_human_sweep_file_is_the_two_streams_four_learners_and_three_seeds_at_the_specs_budget():
    """sweeps/humans.yaml (#24's grid): both streams of real people, at their own 1M a teammate."""
    from concordctl.sweep.spec import load_sweep

    root = Path(__file__).resolve().parents[1]
    sweep = load_sweep(root / "sweeps" / "humans.yaml")
    assert sweep.streams == ["humans_cramped_room", "humans_coordination_ring"] and sweep.seeds == [0, 1, 2]
    assert [l.algo for l in sweep.learners] == ["concord", "oracle", "ewc", "vanilla"]
    assert sweep.steps_per_teammate is None  # each stream's own budget
    assert {load_stream(s, resolve=False).steps_per_teammate for s in sweep.streams} == {1_000_000}
