"""Stream specs (``concordctl.streams``): the built-in specs, resolution against a zoo, the errors.

What is checked: every spec in ``stream_specs/`` parses; ``find_stream`` finds specs by name (the
working directory's ``stream_specs/`` first, then the repository's) and by path; selectors expand
in zoo order (``Zoo.ids()``) filtered by layout, kind, checkpoint and glob; default labels are the
id's middle segment (the full id where two would collide); ``to_dict``/``from_dict`` round-trip
through JSON; and every malformed spec gives one ``StreamError`` naming the file and the dotted
field.  The test zoos hold scripted (uniform / categorical) policies only, so this file is fast.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml

from concordctl.errors import ConcordError
from concordctl.streams import (
    BUILTIN_DIR,
    EnvSpec,
    EvalSpec,
    Selector,
    StreamError,
    StreamSpec,
    TaskSpec,
    default_label,
    find_stream,
    from_dict,
    list_streams,
    load_stream,
    parse_budget,
    resolve,
    to_dict,
)
from concordctl.teammates.store import TrajectorySet

LAYOUT = "coordination_ring"
BUILTINS = ("coord_ring", "asymmetric_advantages", "many_orders", "open_asymmetric_advantages", "quickstart",
            "cramped_room_pop")


# --------------------------------------------------------------------------------------------
# test zoos (scripted policies: no training)
# --------------------------------------------------------------------------------------------

def _record(entry_id: str, kind: str, layout: str, checkpoint: str | None, logits=None):
    import torch

    from concordctl.teammates.policies import CategoricalPolicy, UniformPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord

    net = UniformPolicy() if logits is None else CategoricalPolicy(logits=torch.tensor(logits))
    prov = {"kind": kind, "layout": layout}
    if checkpoint is not None:
        prov["checkpoint"] = checkpoint
    return PolicyRecord(entry_id, net.architecture(), "lossless", to_arrays(net), prov, {})


def _write_zoo(path: Path, records, trajectories=()) -> Path:
    from concordctl.teammates.store import ZooWriter

    with ZooWriter(path) as w:
        for r in records:
            w.put(r)
        for t in trajectories:
            w.put_trajectories(t)
    return path


@pytest.fixture(scope="module")
def ring_zoo(tmp_path_factory) -> Path:
    """coordination_ring: mep-0..7 (mid + final), hsp-0..3 (final), a scripted policy, a
    cramped_room policy and a trajectory set."""
    recs = []
    for m in range(8):
        for cp in ("mid", "final"):
            recs.append(_record(f"{LAYOUT}/mep-{m}/{cp}", "mep", LAYOUT, cp))
    for k in range(4):
        recs.append(_record(f"{LAYOUT}/hsp-{k}/final", "hsp", LAYOUT, "final", logits=[float(k), 0, 0, 0, 0, 1]))
    recs.append(_record(f"{LAYOUT}/lazy", "scripted", LAYOUT, None, logits=[0, 0, 0, 0, 3, 0]))
    recs.append(_record("cramped_room/mep-0/final", "mep", "cramped_room", "final"))
    import numpy as np

    traj = TrajectorySet(f"human/{LAYOUT}/train", {"actions": np.zeros((3, 2), np.int8)},
                         {"kind": "human", "layout": LAYOUT})
    return _write_zoo(tmp_path_factory.mktemp("zoo") / "ring.h5", recs, [traj])


@pytest.fixture(scope="module")
def cramped_zoo(tmp_path_factory) -> Path:
    """What `zoo build --layout cramped_room --mep 1 --hsp 2 --scripted` names its entries (weights scripted)."""
    recs = [_record(f"cramped_room/sp-0/{cp}", "sp", "cramped_room", cp) for cp in ("init", "mid", "final")]
    recs += [_record(f"cramped_room/script-{r}", "scripted", "cramped_room", None) for r in ("onion", "dish", "all")]
    recs += [_record(f"cramped_room/hsp-{k}/{cp}", "hsp", "cramped_room", cp)
             for k in range(2) for cp in ("init", "final")]
    return _write_zoo(tmp_path_factory.mktemp("zoo") / "cramped_room.h5", recs)


@pytest.fixture(scope="module")
def combat_zoo(tmp_path_factory) -> Path:
    recs = [_record(f"3m/dop-{lvl}/final", "imported", "3m", "final") for lvl in ("P", "M", "E")]
    recs.append(_record("4m/dop-P/final", "imported", "4m", "final"))
    return _write_zoo(tmp_path_factory.mktemp("zoo") / "3m.h5", recs)


def base(zoo: Path | str) -> dict:
    return {
        "name": "test_stream",
        "description": "a test stream",
        "env": {"family": "overcooked", "layout": LAYOUT, "horizon": 400},
        "zoo": str(zoo),
        "teammates": [
            f"{LAYOUT}/mep-0/final",
            {"id": f"{LAYOUT}/hsp-1/final", "label": "hsp-one"},
            {"select": {"kind": "mep", "checkpoint": "final", "count": 3, "match": f"{LAYOUT}/mep-[1-7]/*"}},
        ],
        "steps_per_teammate": "200k",
        "eval": {"test_episodes": 8, "recognition_episodes": 2},
        "learner": {"beta_reg": 2.0, "hidden": [64, 64]},
    }


def write(tmp_path: Path, data, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def error_of(path: Path, **kw) -> str:
    with pytest.raises(StreamError) as exc:
        load_stream(path, **kw)
    msg = str(exc.value)
    assert str(path) in msg, msg
    assert isinstance(exc.value, ConcordError)
    return msg


# --------------------------------------------------------------------------------------------
# the built-in specs, finding specs
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_spec_parses(name):
    spec = load_stream(name, resolve=False)
    assert spec.name == name and spec.path.resolve() == BUILTIN_DIR / f"{name}.yaml"
    assert spec.env.family == "overcooked" and spec.env.horizon == 400
    assert spec.zoo == Path("zoo") / f"{spec.env.layout}.h5"
    if name == "quickstart":  # zoo ids, resolved without a zoo
        assert all(isinstance(t, TaskSpec) for t in spec.tasks)
    else:
        assert all(isinstance(t, Selector) for t in spec.tasks) and not spec.resolved
    assert spec.description
    assert json.loads(json.dumps(to_dict(spec))) == to_dict(spec)


def test_builtin_spec_contents():
    want = {"coord_ring": ("coordination_ring", 5_000_000), "asymmetric_advantages": ("asymmetric_advantages_s8", 10_000_000),
            "many_orders": ("many_orders", 7_000_000), "open_asymmetric_advantages": ("open_asymmetric_advantages", 7_000_000)}
    for name, (layout, steps) in want.items():
        spec = load_stream(name, resolve=False)
        assert (spec.env.layout, spec.steps_per_teammate) == (layout, steps)
        assert spec.tasks == (Selector(("mep",), ("final",), None, 8), Selector(("hsp",), ("final",), None, 4))
        assert spec.eval == EvalSpec(32, 2)
    q = load_stream("quickstart", resolve=False)
    assert (q.env.layout, q.steps_per_teammate, q.eval) == ("cramped_room", 2_000_000, EvalSpec(32, 2, 0.05))
    assert q.zoo == Path("zoo/cramped_room.h5")
    assert [t.ids for t in q.tasks] == [(f"cramped_room/script-{r}",) for r in ("onion", "dish")]
    assert "concordctl zoo build --layout cramped_room --scripted" in q.description
    pop = load_stream("cramped_room_pop", resolve=False)
    assert (pop.env.layout, pop.steps_per_teammate) == ("cramped_room", 500_000)
    assert [t.count for t in pop.tasks] == [1, 2]
    assert "concordctl zoo build --layout cramped_room --mep 1 --hsp 2 --budget quick" in pop.description


def test_list_and_find_streams(tmp_path, monkeypatch):
    assert set(BUILTINS) <= set(list_streams())
    monkeypatch.chdir(tmp_path)  # no ./stream_specs here: the repository's folder is used
    assert find_stream("coord_ring") == BUILTIN_DIR / "coord_ring.yaml"
    assert find_stream("coord_ring").is_file()
    assert set(list_streams()) == {p.stem for p in BUILTIN_DIR.glob("*.y*ml")}
    with pytest.raises(StreamError) as exc:
        find_stream("coord_rign")
    msg = str(exc.value)
    assert "unknown stream 'coord_rign'" in msg and "did you mean 'coord_ring'" in msg
    assert all(n in msg for n in BUILTINS)
    with pytest.raises(StreamError, match="not found"):
        find_stream("nothing/here.yaml")
    # a spec in ./stream_specs/ comes before the repository's, and adds to the listing
    (tmp_path / "stream_specs").mkdir()
    local = tmp_path / "stream_specs" / "coord_ring.yml"
    local.write_text("x: 1\n")
    (tmp_path / "stream_specs" / "mine.yaml").write_text("x: 1\n")
    assert find_stream("coord_ring") == Path("stream_specs/coord_ring.yml")
    assert "mine" in list_streams()
    # a path is taken as it is
    p = write(tmp_path, base("z.h5"), "other.yaml")
    assert find_stream(p) == p and find_stream(str(p)) == p


# --------------------------------------------------------------------------------------------
# parsing and resolution
# --------------------------------------------------------------------------------------------

def test_parse_without_zoo(tmp_path):
    spec = load_stream(write(tmp_path, base(tmp_path / "absent.h5")), resolve=False)
    assert spec.name == "test_stream" and spec.description == "a test stream"
    assert spec.env == EnvSpec("overcooked", LAYOUT, 400)
    assert spec.steps_per_teammate == 200_000 and spec.eval == EvalSpec(8, 2)
    assert spec.learner == {"beta_reg": 2.0, "hidden": [64, 64]}
    assert spec.tasks[:2] == (TaskSpec("mep-0", (f"{LAYOUT}/mep-0/final",)), TaskSpec("hsp-one", (f"{LAYOUT}/hsp-1/final",)))
    assert spec.tasks[2] == Selector(("mep",), ("final",), f"{LAYOUT}/mep-[1-7]/*", 3)
    assert not spec.resolved and spec.total_steps is None


def test_resolution_in_zoo_order(tmp_path, ring_zoo):
    spec = load_stream(write(tmp_path, base(ring_zoo)))
    assert spec.resolved and spec.zoo == ring_zoo
    assert [t.ids[0] for t in spec.tasks] == [f"{LAYOUT}/mep-0/final", f"{LAYOUT}/hsp-1/final", f"{LAYOUT}/mep-1/final",
                                             f"{LAYOUT}/mep-2/final", f"{LAYOUT}/mep-3/final"]
    assert spec.labels == ["mep-0", "hsp-one", "mep-1", "mep-2", "mep-3"]
    assert spec.total_steps == 5 * 200_000
    # selectors: no count = every match; kind and checkpoint lists; the stream's layout only
    data = base(ring_zoo)
    data["teammates"] = [{"select": {"checkpoint": "mid"}}, {"select": {"kind": ["hsp", "scripted"]}}]
    spec = load_stream(write(tmp_path, data))
    assert spec.teammate_ids == [f"{LAYOUT}/mep-{m}/mid" for m in range(8)] + \
        [f"{LAYOUT}/hsp-{k}/final" for k in range(4)] + [f"{LAYOUT}/lazy"]
    assert spec.labels[-1] == "lazy"  # layout/member: the member is the label
    assert "cramped_room/mep-0/final" not in spec.teammate_ids


def test_default_labels_fall_back_to_the_id_when_they_collide(tmp_path, ring_zoo):
    assert default_label("coordination_ring/mep-3/final") == "mep-3" and default_label("a/b") == "b" and default_label("ab") == "ab"
    data = base(ring_zoo)
    data["teammates"] = [f"{LAYOUT}/mep-0/mid", {"select": {"kind": "mep", "checkpoint": "final", "count": 2}},
                         {"id": f"{LAYOUT}/hsp-0/final", "label": "P&E"}]
    spec = load_stream(write(tmp_path, data))
    assert spec.labels == [f"{LAYOUT}/mep-0/mid", f"{LAYOUT}/mep-0/final", "mep-1", "P&E"]
    # an explicit label wins; a default label equal to it falls back to the full id
    data["teammates"] = [f"{LAYOUT}/mep-0/final", {"id": f"{LAYOUT}/hsp-1/final", "label": "mep-0"}]
    assert load_stream(write(tmp_path, data)).labels == [f"{LAYOUT}/mep-0/final", "mep-0"]


def test_builtin_specs_resolve_against_their_zoos(ring_zoo, cramped_zoo):
    q = load_stream("cramped_room_pop", zoo_override=cramped_zoo)
    assert q.teammate_ids == ["cramped_room/sp-0/final", "cramped_room/hsp-0/final", "cramped_room/hsp-1/final"]
    assert q.labels == ["sp-0", "hsp-0", "hsp-1"] and q.zoo == cramped_zoo
    q = load_stream("quickstart", zoo_override=cramped_zoo)
    assert q.teammate_ids == [f"cramped_room/script-{r}" for r in ("onion", "dish")]
    assert q.labels == ["script-onion", "script-dish"]
    ring = load_stream("coord_ring", zoo_override=ring_zoo)
    assert len(ring.tasks) == 12
    assert ring.labels == [f"mep-{m}" for m in range(8)] + [f"hsp-{k}" for k in range(4)]
    assert load_stream("coord_ring", resolve=False, zoo_override=ring_zoo).zoo == ring_zoo


def test_defaults_alias_and_relative_zoo(tmp_path, monkeypatch, ring_zoo):
    (tmp_path / "zoo").mkdir()
    (tmp_path / "zoo" / f"{LAYOUT}.h5").write_bytes(ring_zoo.read_bytes())
    write(tmp_path, {"env": {"layout": "random1"}, "teammates": [f"{LAYOUT}/hsp-2/final"],
                         "steps_per_teammate": 1000}, "tiny-stream.v1.yaml")
    monkeypatch.chdir(tmp_path)
    spec = load_stream("tiny-stream.v1.yaml")
    assert spec.name == "tiny-stream.v1"  # the file stem
    assert spec.env == EnvSpec("overcooked", LAYOUT, 400)  # alias canonicalised, horizon default
    assert spec.zoo == Path("zoo") / f"{LAYOUT}.h5"  # default zoo, relative to the working directory
    assert spec.eval == EvalSpec() == EvalSpec(32, 2) and spec.learner == {} and spec.description == ""
    assert spec.labels == ["hsp-2"]


@pytest.mark.parametrize("raw,want", [(200000, 200000), ("200k", 200_000), ("5M", 5_000_000), ("1.5M", 1_500_000),
                                      ("200_000", 200_000), (5.0e6, 5_000_000), ("10m", 10_000_000), (" 7 M ", 7_000_000)])
def test_budget_forms(raw, want):
    assert parse_budget(raw) == want


def test_combat_family(tmp_path, combat_zoo):
    data = {"env": {"family": "combat", "layout": "3m", "horizon": 60}, "zoo": str(combat_zoo),
            "teammates": [{"id": "3m/dop-P/final", "label": "P"}, "3m/dop-E/final"], "steps_per_teammate": "1M"}
    spec = load_stream(write(tmp_path, data))
    assert spec.env == EnvSpec("combat", "3m", 60)
    assert spec.tasks == (TaskSpec("P", ("3m/dop-P/final",)), TaskSpec("dop-E", ("3m/dop-E/final",)))
    # 3m has one teammate unit: a pair is refused when the spec is read, naming the task
    pair = copy.deepcopy(data)
    pair["teammates"][0] = {"ids": ["3m/dop-P/final", "3m/dop-M/final"], "label": "P&M"}
    msg = error_of(write(tmp_path, pair))
    assert "teammates[0]" in msg and "map 3m has 1 teammate unit" in msg
    # 4m has two: a pair is one task, and its default label joins the two
    four = {"env": {"family": "combat", "layout": "4m", "horizon": 60}, "zoo": str(combat_zoo),
            "teammates": [{"ids": ["3m/dop-P/final", "3m/dop-M/final"]}], "steps_per_teammate": "1M"}
    assert load_stream(write(tmp_path, four), resolve=False).labels[0] == "dop-P+dop-M"
    data["env"]["layout"] = "2z1s"  # the paper's other spelling is its own map (1 stalker, 2 zealots)
    assert load_stream(write(tmp_path, data), resolve=False).env.layout == "2z1s"
    data["env"]["layout"] = "3m"
    data["teammates"] = [{"ids": ["4m/dop-P/final"]}]
    msg = error_of(write(tmp_path, data))
    assert "teammates[0]" in msg and "layout '4m'" in msg and "'3m'" in msg


def test_to_dict_from_dict_round_trip(tmp_path, ring_zoo):
    for resolve_it in (False, True):
        spec = load_stream(write(tmp_path, base(ring_zoo)), resolve=resolve_it)
        d = json.loads(json.dumps(to_dict(spec)))
        assert d["resolved"] is resolve_it
        back = from_dict(d)
        assert back == spec and back.learner == spec.learner and back.path == spec.path
        assert to_dict(back) == d
    drawn = base(ring_zoo)
    drawn["eval"]["recognition_draws"] = 4  # written when set, so earlier runs' records stay the same
    spec4 = load_stream(write(tmp_path, drawn), resolve=False)
    assert spec4.eval.recognition_draws == 4 and to_dict(spec4)["eval"]["recognition_draws"] == 4
    assert from_dict(json.loads(json.dumps(to_dict(spec4)))) == spec4
    assert "recognition_draws" not in to_dict(spec)["eval"] and spec.eval.recognition_draws is None
    # an unresolved spec can be resolved later
    unresolved = load_stream(write(tmp_path, base(ring_zoo)), resolve=False)
    assert resolve(from_dict(to_dict(unresolved))) == load_stream(write(tmp_path, base(ring_zoo)))
    # from_dict checks what it is given
    d = to_dict(spec)
    d["tasks"][0]["lable"] = "x"
    with pytest.raises(StreamError, match=r"stream config: field 'tasks\[0\]\.lable': unknown key"):
        from_dict(d)
    d = to_dict(spec)
    d["steps_per_teammate"] = 0
    with pytest.raises(StreamError, match="field 'steps_per_teammate': must be positive"):
        from_dict(d)


# --------------------------------------------------------------------------------------------
# errors: each names the file and the field
# --------------------------------------------------------------------------------------------

def _set(d: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d[k]
    last = keys[-1]
    if value is _DEL:
        del d[last]
    elif isinstance(d, list):
        d[int(last)] = value
    else:
        d[last] = value


_DEL = object()

SCHEMA_ERRORS = [
    # (where to change, new value, the field in the message, text the message holds)
    ("stepz", 1, "stepz", ["unknown key 'stepz'", "allowed keys: name, description, env, zoo, teammates"]),
    ("env.hoizon", 400, "env.hoizon", ["unknown key", "did you mean 'horizon'", "family, layout, horizon"]),
    ("teammates.1.lable", "x", "teammates[1].lable", ["unknown key 'lable'", "id, ids, label, select"]),
    ("teammates.2.select.kindd", "mep", "teammates[2].select.kindd", ["kind, checkpoint, match, count"]),
    ("eval.episodes", 3, "eval.episodes", ["test_episodes, recognition_episodes"]),
    ("steps_per_teammate", [1], "steps_per_teammate", ["a list"]),
    ("steps_per_teammate", 0, "steps_per_teammate", ["must be positive"]),
    ("steps_per_teammate", "-5M", "steps_per_teammate", ["-5M"]),
    ("steps_per_teammate", "lots", "steps_per_teammate", ["\"5M\""]),
    ("steps_per_teammate", True, "steps_per_teammate", ["a boolean"]),
    ("steps_per_teammate", _DEL, "steps_per_teammate", ["missing"]),
    ("eval.test_episodes", 0, "eval.test_episodes", ["positive integer, got 0"]),
    ("eval.recognition_episodes", "two", "eval.recognition_episodes", ["a string"]),
    ("eval.recognition_draws", 3, "eval.recognition_draws", ["must divide eval.test_episodes (8), got 3", "allowed: 1, 2, 4, 8"]),
    ("eval.recognition_draws", 0, "eval.recognition_draws", ["positive integer, got 0"]),
    ("eval", [1], "eval", ["a list"]),
    ("eval.epsilon", 1.5, "eval.epsilon", ["a number from 0 to 1", "1.5"]),
    ("eval.epsilon", "some", "eval.epsilon", ["a number from 0 to 1", "a string"]),
    ("env.horizon", -1, "env.horizon", ["positive integer, got -1"]),
    ("env.horizon", 1.5, "env.horizon", ["a number"]),
    ("env.family", "starcraft", "env.family", ["'starcraft'", "overcooked, combat"]),
    ("env.layout", "nowhere", "env.layout", ["unknown layout 'nowhere'", "coordination_ring", "random1"]),
    ("env.layout", "kitchens/mine.yaml", "env.layout", ["kitchens/mine.yaml: layout file not found"]),
    ("env.layout", _DEL, "env.layout", ["missing"]),
    ("env", _DEL, "env", ["missing"]),
    ("env", "coordination_ring", "env", ["a string"]),
    ("teammates.2.select.kind", "mepp", "teammates[2].select.kind", ["'mepp'", "sp, mep, hsp, bc, scripted, imported"]),
    ("teammates.2.select.kind", ["mep", 3], "teammates[2].select.kind[1]", ["3"]),
    ("teammates.2.select.checkpoint", "last", "teammates[2].select.checkpoint", ["init, mid, final"]),
    ("teammates.2.select.count", 0, "teammates[2].select.count", ["positive"]),
    ("teammates.2.select.match", 7, "teammates[2].select.match", ["glob"]),
    ("teammates.2.select", "mep", "teammates[2].select", ["a string"]),
    ("teammates.2.label", "x", "teammates[2].label", ["takes no label"]),
    ("teammates.1.select", {"kind": "mep"}, "teammates[1]", ["exactly one of id, ids, select", "id, select"]),
    ("teammates.1", {"label": "x"}, "teammates[1]", ["missing the teammate"]),
    ("teammates.1.label", "", "teammates[1].label", ["non-empty string"]),
    ("teammates.0", {"id": f"{LAYOUT}/mep-0/final", "label": "hsp-one"}, "teammates[1].label",
     ["duplicate label 'hsp-one'", "already the label of teammates[0]"]),
    ("teammates.0", 5, "teammates[0]", ["an integer"]),
    ("teammates.0", "coordination_ring//x", "teammates[0]", ["not a valid zoo id"]),
    ("teammates.0", {"ids": [f"{LAYOUT}/mep-0/final", f"{LAYOUT}/mep-1/final"]}, "teammates[0].ids",
     ["exactly one teammate"]),
    ("teammates.0", {"ids": []}, "teammates[0].ids", ["non-empty list"]),
    ("teammates.0", {"ids": ["3m/a/final", "3m/a/final"]}, "teammates[0].ids[1]", ["duplicate teammate"]),
    ("teammates.0", f"{LAYOUT}/hsp-1/final", "teammates[1]", ["duplicate teammate", "already in teammates[0]"]),
    ("teammates", [], "teammates", ["zero tasks"]),
    ("teammates", _DEL, "teammates", ["missing"]),
    ("teammates", {"a": 1}, "teammates", ["a mapping"]),
    ("learner", [1, 2], "learner", ["mapping of hyper-parameter overrides"]),
    ("learner", {1: 2}, "learner", ["keys must be strings"]),
    ("learner.nested", {"x": float("nan")}, "learner.nested.x", ["finite"]),
    ("name", "bad name!", "name", ["letters, digits and _ . -"]),
    ("description", ["x"], "description", ["expected a string"]),
    ("zoo", 3, "zoo", ["path of a zoo file"]),
]


@pytest.mark.parametrize("where,value,field,texts", SCHEMA_ERRORS, ids=[f"{w}={v!r}"[:60] for w, v, _, _ in SCHEMA_ERRORS])
def test_schema_errors(tmp_path, where, value, field, texts):
    data = base(tmp_path / "absent.h5")
    _set(data, where, value)
    msg = error_of(write(tmp_path, data), resolve=False)
    assert f"field '{field}'" in msg, msg
    for t in texts:
        assert t in msg, msg


def test_combat_schema_errors(tmp_path):
    data = {"env": {"family": "combat", "layout": "5m", "horizon": 60}, "teammates": ["5m/x/final"],
            "steps_per_teammate": 10}
    msg = error_of(write(tmp_path, data), resolve=False)
    assert "field 'env.layout'" in msg and "3m, 4m, 2s1z" in msg
    data["env"] = {"family": "combat", "layout": "3m"}
    msg = error_of(write(tmp_path, data), resolve=False)
    assert "field 'env.horizon'" in msg and "no default" in msg


@pytest.mark.parametrize("text,texts", [
    ("env: {family: overcooked, layout: coordination_ring\nteammates: [a]\n", ["malformed YAML", "line "]),
    ("env:\n  layout: x\n   horizon: 3\n", ["malformed YAML", "line 3", "horizon: 3"]),
    ("name: a\nname: b\nsteps_per_teammate: 1\n", ["malformed YAML", "line 2", "duplicate key 'name'"]),
    ("", ["the spec is empty"]),
    ("- a\n- b\n", ["expected a mapping"]),
])
def test_malformed_files(tmp_path, text, texts):
    msg = error_of(write(tmp_path, text), resolve=False)
    for t in texts:
        assert t in msg, msg


RESOLVE_ERRORS = [
    ("teammates.0", f"{LAYOUT}/mep-9/final", "teammates[0]", ["'coordination_ring/mep-9/final' is not in the zoo",
                                                           "did you mean", "holds 22 policies"]),
    ("teammates.0", f"human/{LAYOUT}/train", "teammates[0]", ["is a trajectory set", "not a policy"]),
    ("teammates.0", "cramped_room/mep-0/final", "teammates[0]", ["layout 'cramped_room'", "stream plays 'coordination_ring'"]),
    ("teammates.2.select.count", 9, "teammates[2].select.count", ["asks for 9", "only 7"]),
    ("teammates.2.select.match", "*/mep-99/*", "teammates[2].select", ["matches no policy",
                                                                      "concordctl zoo build --layout coordination_ring --mep 3"]),
    ("teammates.2.select.match", "*", "teammates[2].select", ["duplicate teammate 'coordination_ring/mep-0/final'",
                                                             "already in teammates[0]"]),
    ("teammates.1", {"id": f"{LAYOUT}/mep-1/final", "label": "mep-2"}, "teammates[2].select", ["duplicate"]),
]


@pytest.mark.parametrize("where,value,field,texts", RESOLVE_ERRORS, ids=[f"{w}={v!r}"[:60] for w, v, _, _ in RESOLVE_ERRORS])
def test_resolution_errors(tmp_path, ring_zoo, where, value, field, texts):
    data = base(ring_zoo)
    _set(data, where, value)
    msg = error_of(write(tmp_path, data))
    assert f"field '{field}" in msg, msg
    for t in texts:
        assert t in msg, msg


def test_zoo_file_errors(tmp_path, ring_zoo):
    p = write(tmp_path, base(tmp_path / "absent.h5"), "absent.yaml")
    msg = error_of(p)
    assert "field 'zoo'" in msg and "absent.h5 not found" in msg
    assert "concordctl zoo build --layout coordination_ring --mep 3" in msg
    msg = error_of(find_stream("coord_ring"), zoo_override=tmp_path / "nope.h5")
    assert "coord_ring.yaml" in msg and "--mep 8 --hsp 4" in msg and "given in place of" in msg
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    msg = error_of(write(tmp_path, base(junk), "junk.yaml"))
    assert "field 'zoo'" in msg and "not a readable zoo file" in msg
    # parsing without resolving never opens the zoo
    assert load_stream(p, resolve=False).zoo == tmp_path / "absent.h5"


def test_selector_layout_filter_and_scripted_checkpoint(tmp_path, ring_zoo):
    data = base(ring_zoo)
    data["teammates"] = [{"select": {"kind": "scripted", "checkpoint": "final"}}]
    msg = error_of(write(tmp_path, data))
    assert "field 'teammates[0].select'" in msg and "matches no policy" in msg
    data["env"]["layout"] = "cramped_room"
    data["teammates"] = [{"select": {"kind": "mep", "count": 2}}]
    msg = error_of(write(tmp_path, data))
    assert "only 1" in msg and "cramped_room/mep-0/final" in msg


def test_streamspec_is_frozen():
    spec = StreamSpec("s", None, EnvSpec("overcooked", LAYOUT, 400), Path("z.h5"), (TaskSpec("a", ("x/a/final",)),), 10)
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "t"  # type: ignore[misc]
    assert spec.resolved and spec.eval == EvalSpec() and spec.learner == {} and spec.description == ""


def test_the_examples_in_the_docs_parse(tmp_path):
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "streams.md").read_text()
    blocks = re.findall(r"```yaml\n(.*?)```", text, re.DOTALL)
    assert len(blocks) >= 2
    specs = [load_stream(write(tmp_path, b, f"example{i}.yaml"), resolve=False) for i, b in enumerate(blocks)]
    assert specs[0].env.layout == LAYOUT and specs[0].steps_per_teammate == 5_000_000
    assert specs[1].env == EnvSpec("combat", "4m", 60) and specs[1].labels == ["P&P", "P&E"]
