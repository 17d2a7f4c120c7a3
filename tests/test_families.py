"""The env family registry (concordctl.zoo.families) is the one place that tells the families
apart: every entry takes a minimal stream spec and builds its team env, an unknown family is one
clear error naming the allowed ones, and no other module compares a family's name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import concordctl
from concordctl.streams import StreamError
from concordctl.streams.spec import _parse
from concordctl.zoo.families import FAMILIES, UnknownFamily, get_family

PACKAGE = Path(concordctl.__file__).parent
REGISTRY = PACKAGE / "zoo" / "families.py"


def _minimal(name: str) -> dict:
    """A spec of the family's first layout, with one task of as many (made-up) teammates as it holds."""
    fam = FAMILIES[name]
    layout = fam.layouts()[0]
    n = 1
    while fam.task_error(layout, tuple(f"{layout}/p-{i}/final" for i in range(n))):
        n += 1
        assert n < 16, f"{name}: no task size is accepted on {layout}"
    env = {"family": name, "layout": layout}
    if fam.default_horizon is None:
        env["horizon"] = 20
    return {"name": "minimal", "env": env, "teammates": [{"ids": [f"{layout}/p-{i}/final" for i in range(n)]}],
            "steps_per_teammate": 1000}


def test_families_are_named_by_their_keys():
    assert list(FAMILIES) == ["overcooked", "combat"]
    assert all(f.name == key for key, f in FAMILIES.items())
    assert get_family("combat") is FAMILIES["combat"]


@pytest.mark.parametrize("bad", ["bogus", "", 3, None, ["overcooked"]])
def test_an_unknown_family_names_the_allowed_ones(bad):
    with pytest.raises(UnknownFamily, match=r"is not a known family; allowed: overcooked, combat"):
        get_family(bad)
    with pytest.raises(StreamError, match=r"field 'env.family': .* is not a known family; allowed: overcooked, combat"):
        _parse({"name": "x", "env": {"family": bad, "layout": "x"}, "teammates": ["a/b/c"],
                "steps_per_teammate": 10}, "f.yaml", None, None)


@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_family_validates_a_minimal_spec_and_builds_its_env(name):
    fam = FAMILIES[name]
    spec = _parse(_minimal(name), "f.yaml", None, None)
    assert spec.env.family == name and spec.env.layout in fam.layouts()
    assert spec.env.horizon == (fam.default_horizon or 20)
    assert fam.planned_task_steps(spec) >= spec.steps_per_teammate
    # an unknown layout of the family is refused at env.layout
    bad = _minimal(name)
    bad["env"]["layout"] = "no-such-layout"
    with pytest.raises(StreamError, match=r"field 'env.layout'"):
        _parse(bad, "f.yaml", None, None)
    # the learner's team env, of the spec's horizon and with the sizes the learners read
    env = fam.make_env(spec, _no_team(name, spec), 2, seed=0)
    assert env.horizon == spec.env.horizon and env.num_envs == 2
    for attr in ("obs_dim", "state_dim", "n_ai", "n_actions"):
        assert int(getattr(env, attr)) > 0, attr
    assert int(env.n_teammates) >= 0
    for method in ("reset", "step", "record", "decode", "masks"):
        assert callable(getattr(env, method)), method
    assert fam.listing().rows and len(fam.listing().rows) == len(fam.layouts())


def _no_team(name: str, spec):
    """An empty team of the family (no zoo needed to build the env; nothing here steps it)."""
    if name == "overcooked":
        from concordctl.teammates.play import Team

        return Team([], [])
    from concordctl.learners.combat_team import CombatTeam

    return CombatTeam([[None] * len(t.ids) for t in spec.tasks], [list(t.ids) for t in spec.tasks])


def test_the_runs_env_is_the_family_s():
    from concordctl.learners.combat_team import CombatTeamEnv
    from concordctl.learners.teamenv import OvercookedTeamEnv
    from concordctl.runs.run import make_env

    o = _parse(_minimal("overcooked"), "f.yaml", None, None)
    c = _parse(_minimal("combat"), "f.yaml", None, None)
    assert isinstance(make_env(o, _no_team("overcooked", o), 1, 0), OvercookedTeamEnv)
    assert isinstance(make_env(c, _no_team("combat", c), 1, 0), CombatTeamEnv)


def _family_names() -> set[str]:
    return set(FAMILIES)


def _is_family_ref(node: ast.AST) -> bool:
    return (isinstance(node, ast.Name) and node.id == "family") or (isinstance(node, ast.Attribute)
                                                                     and node.attr == "family")


def _names_a_family(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant):
        return node.value in _family_names()
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return any(_names_a_family(e) for e in node.elts)
    return False


def family_switches(source: str, filename: str = "<src>") -> list[str]:
    """Comparisons that switch on a family by its name: ``x.family == "combat"``, ``family in
    ("overcooked", ...)``, ``"overcooked" != f`` (any comparison with a family's name as a literal)."""
    out = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(_names_a_family(o) for o in operands):
                out.append(f"{filename}:{node.lineno}: {ast.unparse(node)}")
            elif any(_is_family_ref(o) for o in operands) and any(isinstance(o, ast.Constant) and isinstance(o.value, str)
                                                                 for o in operands):
                out.append(f"{filename}:{node.lineno}: {ast.unparse(node)}")
    return out


def test_the_scan_sees_a_switch():
    assert family_switches('if spec.env.family == "combat":\n    pass\n')
    assert family_switches('ok = family in ("overcooked", "combat")\n')
    assert family_switches('ok = "overcooked" != spec.env.family\n')
    assert not family_switches('fam = get_family(spec.env.family)\nok = family not in FAMILIES\n')


def test_no_module_switches_on_a_family_outside_the_registry():
    """Only concordctl/zoo/families.py tells the families apart: every other module asks its entry."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path != REGISTRY:
            found += family_switches(path.read_text(), str(path.relative_to(PACKAGE.parent)))
    assert not found, "switch on a family outside concordctl/zoo/families.py:\n" + "\n".join(found)


def test_no_module_lists_the_families_outside_the_registry():
    """No other module keeps its own tuple of the families' names (streams' FAMILIES is the registry's keys)."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == REGISTRY:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                names = {e.value for e in node.elts if isinstance(e, ast.Constant)} & _family_names()
                if len(names) > 1:
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {ast.unparse(node)}")
    assert not found, "\n".join(found)


def test_streams_families_are_the_registry_s():
    from concordctl import streams

    assert streams.FAMILIES == tuple(FAMILIES)
    assert not hasattr(streams, "COMBAT_MAPS")


def test_a_family_without_layout_files_refuses_one():
    spec = _minimal("combat")
    spec["env"]["layout_file"] = "a.yaml"
    with pytest.raises(StreamError, match=r"field 'env.layout_file': only Overcooked layouts come from files"):
        _parse(spec, "f.yaml", None, None)


def test_budget_notes_come_from_the_family():
    from concordctl.runs.run import budget_note, planned_task_steps

    o = _parse({**_minimal("overcooked"), "steps_per_teammate": 1000}, "f.yaml", None, None)
    assert planned_task_steps(o) == 1200 and "3 episodes" in budget_note(o)
    c = _parse({**_minimal("combat"), "steps_per_teammate": 1000}, "f.yaml", None, None)
    assert planned_task_steps(c) == 1000 and budget_note(c).startswith("battles end at different times")
