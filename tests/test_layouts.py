"""The layout registry and user layout files.

Expected grids are typed in from FACTS 1.3 (the paper's layouts) or read from the PyPI
``overcooked`` package's own layout files (the layouts it ships); nothing here is copied from
our YAML files.  Every invalid-file case plants one mistake at a known place and checks that the
``LayoutError`` names the file and that place.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from overcooked.mdp import overcooked_mdp  # the reference package (the test extra)

from concordctl.envs.overcooked import LAYOUTS, Layout, LayoutError, get_layout, layout_names, load_layout_file
from concordctl.errors import ConcordError


BUILTIN = {"coordination_ring", "asymmetric_advantages", "cramped_room", "forced_coordination",
           "counter_circuit", "many_orders", "open_asymmetric_advantages", "asymmetric_advantages_s8"}
ALIASES = {"random1": "coordination_ring", "unident_s": "asymmetric_advantages", "random0": "forced_coordination",
           "random3": "counter_circuit", "unident_open": "open_asymmetric_advantages",
           "unident_s8": "asymmetric_advantages_s8"}

# FACTS 1.3, verbatim
FACTS_GRIDS = {
    "coordination_ring": [
        "XXXPX",
        "X 1 P",
        "D2X X",
        "O   X",
        "XOSXX",
    ],
    "asymmetric_advantages": [
        "XXXXXXXXX",
        "O XSXOX S",
        "X   P 1 X",
        "X2  P   X",
        "XXXDXDXXX",
    ],
    "asymmetric_advantages_s8": [
        "XXXXXXXXX",
        "O XSXOX S",
        "D   P   X",
        "X2  P  1X",
        "D   P   X",
        "XXXSXOXDX",
    ],
    "many_orders": [
        "XPPPX",
        "O1 2T",
        "O   T",
        "D   D",
        "XXSXX",
    ],
    "open_asymmetric_advantages": [
        "XXXXXXXXX",
        "X   P 2 O",
        "X   P 1 T",
        "D       X",
        "XSXXXXXXX",
    ],
}

# our name -> the PyPI overcooked package's name for the same grid (its own counter_circuit differs)
SHIPPED = {"cramped_room": "cramped_room", "coordination_ring": "coordination_ring",
           "asymmetric_advantages": "asymmetric_advantages", "forced_coordination": "forced_coordination",
           "counter_circuit": "counter_circuit_o_1order"}

ONION3 = ("onion", "onion", "onion")
TOMATO3 = ("tomato", "tomato", "tomato")
ONION_TOMATO2 = ("onion", "tomato", "tomato")


# ------------------------------------------------------------------------------------------------
# registry
# ------------------------------------------------------------------------------------------------
def test_registry_holds_exactly_the_eight_layouts():
    assert set(layout_names()) == BUILTIN
    assert len(layout_names()) == 8
    assert set(LAYOUTS()) == BUILTIN
    for name in BUILTIN:
        lay = get_layout(name)
        assert isinstance(lay, Layout)
        assert lay.name == name


@pytest.mark.parametrize("alias,name", sorted(ALIASES.items()))
def test_aliases_resolve(alias, name):
    lay = get_layout(alias)
    assert lay.name == name
    assert lay is get_layout(name)
    assert alias in lay.aliases


def test_get_layout_passes_a_layout_through():
    lay = get_layout("cramped_room")
    assert get_layout(lay) is lay


@pytest.mark.parametrize("name", sorted(FACTS_GRIDS))
def test_grids_equal_facts(name):
    lay = get_layout(name)
    assert list(lay.grid) == FACTS_GRIDS[name]
    assert lay.height == len(FACTS_GRIDS[name])
    assert lay.width == len(FACTS_GRIDS[name][0])
    # the start tiles are where the facts put '1' and '2'
    where = {c: (x, y) for y, row in enumerate(FACTS_GRIDS[name]) for x, c in enumerate(row) if c in "12"}
    assert lay.start_positions == (where["1"], where["2"])
    assert all("1" not in r and "2" not in r for r in lay.terrain)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_layouts_equal_the_reference_package_files(name):
    ref = overcooked_mdp.OvercookedGridworld.from_layout_name(SHIPPED[name], old_dynamics=True)
    lay = get_layout(name)
    assert list(lay.terrain) == ["".join(row) for row in ref.terrain_mtx]
    assert lay.start_positions == tuple(tuple(p) for p in ref.start_player_positions)
    assert [list(o) for o in lay.orders] == [list(o["ingredients"]) for o in ref.start_all_orders]
    assert lay.dynamics == "old"


def test_reference_aliases_random0_random3_are_the_same_grids():
    # the package also ships the 2019 data's names random0 / random3
    for alias in ("random0", "random3"):
        ref = overcooked_mdp.OvercookedGridworld.from_layout_name(alias, old_dynamics=True)
        assert list(get_layout(alias).terrain) == ["".join(row) for row in ref.terrain_mtx]


@pytest.mark.parametrize("name", ["many_orders", "open_asymmetric_advantages"])
def test_multi_recipe_orders_values_and_times(name):
    lay = get_layout(name)
    assert set(lay.orders) == {ONION3, TOMATO3, ONION_TOMATO2}
    expected = {ONION3: (20, 20), TOMATO3: (20, 20), ONION_TOMATO2: (10, 10)}
    for order, (value, time) in expected.items():
        assert lay.recipe_value(order) == value
        assert lay.recipe_time(order) == time
        assert lay.delivery_value(order) == value
    # order of ingredients does not matter
    assert lay.delivery_value(("tomato", "onion", "tomato")) == 10
    assert lay.recipe_time(("tomato", "tomato", "onion")) == 10
    assert lay.has_tomatoes


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_delivery_value_of_a_non_order_soup_is_zero(name):
    lay = get_layout(name)
    assert lay.delivery_value(("onion", "onion", "tomato")) == 0  # no layout orders 2 onions + 1 tomato
    assert lay.delivery_value(("onion",)) == 0
    assert lay.delivery_value(("onion", "onion")) == 0
    assert lay.delivery_value(ONION3) == 20


@pytest.mark.parametrize("name", sorted(BUILTIN - {"many_orders", "open_asymmetric_advantages"}))
def test_onion_only_layouts(name):
    lay = get_layout(name)
    assert lay.orders == (ONION3,)
    assert not lay.has_tomatoes
    assert lay.delivery_value(TOMATO3) == 0
    assert lay.recipe_time(ONION3) == 20


def test_unknown_layout_name_lists_the_builtin_names():
    with pytest.raises(LayoutError) as exc:
        get_layout("nosuchlayout")
    msg = str(exc.value)
    assert "nosuchlayout" in msg
    for name in BUILTIN:
        assert name in msg
    assert isinstance(exc.value, ConcordError)


def test_missing_layout_file_names_the_path(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(LayoutError, match="not found") as exc:
        get_layout(str(path))
    assert str(path) in str(exc.value)


# ------------------------------------------------------------------------------------------------
# user layout files
# ------------------------------------------------------------------------------------------------
GOOD_ROWS = [
    "XXPXX",
    "O1 2O",
    "X   X",
    "XDXSX",
]


def yaml_text(rows, orders=(("onion", "onion", "onion"),), extra: str = "", name: str | None = "my_kitchen") -> str:
    lines = []
    if name is not None:
        lines.append(f"name: {name}")
    lines.append("grid:")
    lines += [f'  - "{r}"' for r in rows]
    lines.append("orders:")
    lines += [f"  - [{', '.join(o)}]" for o in orders]
    return "\n".join(lines) + "\n" + extra


def write(tmp_path: Path, text: str, filename: str = "kitchen.yaml") -> Path:
    p = tmp_path / filename
    p.write_text(text)
    return p


def test_valid_yaml_file_loads(tmp_path):
    p = write(tmp_path, yaml_text(GOOD_ROWS, extra="dynamics: old\ncook_time: 20\n"))
    lay = get_layout(str(p))
    assert lay.name == "my_kitchen"
    assert list(lay.grid) == GOOD_ROWS
    assert (lay.width, lay.height) == (5, 4)
    assert lay.start_positions == ((1, 1), (3, 1))
    assert lay.orders == (ONION3,)
    assert lay.delivery_value(ONION3) == 20
    assert load_layout_file(p) == lay
    # the engine plays it
    from concordctl.envs.overcooked import OvercookedVecEnv
    env = OvercookedVecEnv(str(p), num_envs=2)
    assert env.reset().shape == (2, 2, 5, 4, 26)


def test_yaml_file_without_name_takes_the_file_stem(tmp_path):
    p = write(tmp_path, yaml_text(GOOD_ROWS, name=None), "tiny_room.yml")
    assert get_layout(str(p)).name == "tiny_room"


def test_new_dynamics_allow_orders_of_fewer_ingredients(tmp_path):
    p = write(tmp_path, yaml_text(GOOD_ROWS, orders=[("onion", "onion")], extra="dynamics: new\n"))
    lay = get_layout(str(p))
    assert lay.dynamics == "new"
    assert lay.orders == (("onion", "onion"),)


LAYOUT_FILE = '''{
    "grid":  """XXPXX
                O1 2O
                X   X
                XDXSX""",
    "start_bonus_orders": [],
    "start_all_orders" : [
        { "ingredients" : ["onion", "onion", "onion"]}
    ],
    "rew_shaping_params": None
}
'''


def test_valid_overcooked_ai_layout_file_loads(tmp_path):
    p = write(tmp_path, LAYOUT_FILE, "dict_kitchen.layout")
    lay = get_layout(str(p))
    assert lay.name == "dict_kitchen"
    assert list(lay.grid) == GOOD_ROWS
    assert lay.orders == (ONION3,)
    assert lay.dynamics == "old"


def test_reference_package_layout_file_loads_as_our_builtin(tmp_path):
    src = Path(overcooked_mdp.__file__).parent.parent / "data" / "layouts" / "cramped_room.layout"
    dst = tmp_path / "cramped_room.layout"
    shutil.copy(src, dst)
    lay = get_layout(str(dst))
    builtin = get_layout("cramped_room")
    assert lay.grid == builtin.grid
    assert lay.orders == builtin.orders


def test_layout_file_is_parsed_not_executed(tmp_path):
    marker = tmp_path / "executed"
    p = write(tmp_path, f"__import__('pathlib').Path({str(marker)!r}).touch()", "evil.layout")
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p))
    assert str(p) in str(exc.value)
    assert not marker.exists()


def _rows_with(r: int, c: int, ch: str) -> list[str]:
    """GOOD_ROWS with the tile at 1-based row r, column c replaced by ch."""
    rows = list(GOOD_ROWS)
    row = rows[r - 1]
    rows[r - 1] = row[: c - 1] + ch + row[c:]
    return rows


# (case id, grid rows, orders, extra yaml, substrings the message must hold besides the path)
INVALID = [
    ("ragged", GOOD_ROWS[:2] + ["X  X"] + GOOD_ROWS[3:], None, "",
     ["field 'grid'", "row 3", "ragged", "column 5"]),
    ("open_border_left", _rows_with(3, 1, " "), None, "", ["field 'grid'", "row 3, column 1", "open border"]),
    ("open_border_top", _rows_with(1, 4, " "), None, "", ["row 1, column 4", "open border"]),
    ("open_border_bottom", _rows_with(4, 3, " "), None, "", ["row 4, column 3", "open border"]),
    ("start_on_border", _rows_with(4, 5, "2")[:1] + ["O1  O"] + _rows_with(4, 5, "2")[2:], None, "",
     ["row 4, column 5", "open border"]),
    ("no_pot", _rows_with(1, 3, "X"), None, "", ["field 'grid'", "pot", "'P'"]),
    ("no_dish_dispenser", _rows_with(4, 2, "X"), None, "", ["field 'grid'", "dish dispenser", "'D'"]),
    ("no_serving_tile", _rows_with(4, 4, "X"), None, "", ["field 'grid'", "serving", "'S'"]),
    ("no_ingredient_dispenser", ["XXPXX", "X1 2X", "X   X", "XDXSX"], None, "",
     ["field 'grid'", "ingredient dispenser"]),
    ("one_start_tile", _rows_with(2, 4, " "), None, "", ["field 'grid'", "start tiles", "row 2, column 2"]),
    ("three_start_tiles", _rows_with(3, 3, "1"), None, "", ["field 'grid'", "start tiles", "row 3, column 3"]),
    ("unknown_tile", _rows_with(3, 2, "Z"), None, "", ["field 'grid'", "row 3, column 2", "'Z'"]),
    ("lowercase_tile", _rows_with(1, 2, "x"), None, "", ["row 1, column 2", "'x'"]),
    ("unknown_ingredient", GOOD_ROWS, [("onion", "lettuce", "onion")], "", ["orders[0]", "lettuce"]),
    ("unknown_field", GOOD_ROWS, None, "colour: red\n", ["'colour'"]),
    ("two_ingredient_order_old_dynamics", GOOD_ROWS, [("onion", "onion", "onion"), ("onion", "onion")], "",
     ["orders[1]", "3 ingredients"]),
    ("bad_dynamics", GOOD_ROWS, None, "dynamics: fast\n", ["field 'dynamics'", "'fast'"]),
    ("tomato_order_without_dispenser", GOOD_ROWS, [("tomato", "tomato", "tomato")], "",
     ["orders[0]", "'T'"]),
    ("bad_recipe_values", GOOD_ROWS, None, "recipe_values: [20, 30]\n", ["field 'recipe_values'"]),
]


@pytest.mark.parametrize("case,rows,orders,extra,needles", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_yaml_file_raises_layout_error_naming_file_and_place(tmp_path, case, rows, orders, extra, needles):
    text = yaml_text(rows, orders=orders or [ONION3], extra=extra)
    p = write(tmp_path, text, f"{case}.yaml")
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p))
    msg = str(exc.value)
    assert msg.startswith(str(p)), msg
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"
    # a LayoutError is a ConcordError: the CLI turns it into one line and exit code 2
    assert isinstance(exc.value, ConcordError)


def test_invalid_layout_file_format_names_file_row_and_column(tmp_path):
    # an onion dispenser replaced by an unknown tile in the dict-literal format
    p = write(tmp_path, LAYOUT_FILE.replace("O1 2O", "O1 2Q"), "bad.layout")
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p))
    msg = str(exc.value)
    assert str(p) in msg and "row 2, column 5" in msg and "'Q'" in msg


def test_unparsable_files_name_the_file(tmp_path):
    p = write(tmp_path, "grid: [unclosed\n", "broken.yaml")
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p))
    assert str(p) in str(exc.value)
    p2 = write(tmp_path, "{'grid': ", "broken.layout")
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p2))
    assert str(p2) in str(exc.value)


def test_missing_orders_field_is_named(tmp_path):
    p = write(tmp_path, "grid:\n" + "".join(f'  - "{r}"\n' for r in GOOD_ROWS))
    with pytest.raises(LayoutError) as exc:
        get_layout(str(p))
    assert str(p) in str(exc.value) and "'orders'" in str(exc.value)
