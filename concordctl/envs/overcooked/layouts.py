"""Overcooked layouts: the built-in registry (YAML data files) and user layout files.

A layout is a grid of tiles plus its orders, recipe values and cook times, and the dynamics it
uses.  Tiles: ``X`` counter, ``O`` onion dispenser, ``T`` tomato dispenser, ``P`` pot, ``D`` dish
dispenser, ``S`` serving tile, ``1``/``2`` the start tiles of the two chefs, space = floor.

Wherever a layout name is accepted, a path to a layout file is accepted too: our YAML format
(``.yaml``/``.yml``, the fields of the built-in files) or overcooked-ai's ``.layout`` format (a
Python dict literal, read with :func:`ast.literal_eval`, never executed).
"""

from __future__ import annotations

import ast
import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from concordctl.errors import ConcordError

LAYOUT_DIR = Path(__file__).parent / "layouts"
TILES = {" ": "floor", "X": "counter", "O": "onion dispenser", "T": "tomato dispenser", "P": "pot",
         "D": "dish dispenser", "S": "serving tile", "1": "start of chef 1", "2": "start of chef 2"}
INGREDIENTS = ("onion", "tomato")
DYNAMICS = ("old", "new")
_FIELDS = {"name", "aliases", "paper_name", "dynamics", "grid", "orders", "bonus_orders",
           "recipe_values", "recipe_times", "cook_time", "delivery_reward", "order_bonus", "source"}


class LayoutError(ConcordError):
    """A layout file that cannot be used; the message names the file and the place."""


@dataclass(frozen=True)
class Layout:
    """An Overcooked layout with everything the engine needs to play it."""

    name: str
    grid: tuple[str, ...]  # rows, start tiles included
    orders: tuple[tuple[str, ...], ...]  # each a sorted ingredient tuple
    recipe_values: tuple[int, ...] | None = None  # aligned with orders
    recipe_times: tuple[int, ...] | None = None  # aligned with orders
    bonus_orders: tuple[tuple[str, ...], ...] = ()
    cook_time: int = 20  # for recipes without their own time
    delivery_reward: int = 20  # value of a recipe without its own value
    order_bonus: int = 2
    dynamics: str = "old"
    aliases: tuple[str, ...] = ()
    paper_name: str | None = None
    source: str = "builtin"
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def width(self) -> int:
        return len(self.grid[0])

    @property
    def height(self) -> int:
        return len(self.grid)

    @property
    def terrain(self) -> tuple[str, ...]:
        """The grid with the start tiles replaced by floor."""
        return tuple(row.replace("1", " ").replace("2", " ") for row in self.grid)

    @property
    def start_positions(self) -> tuple[tuple[int, int], tuple[int, int]]:
        found = {c: (x, y) for y, row in enumerate(self.grid) for x, c in enumerate(row) if c in "12"}
        return found["1"], found["2"]

    @property
    def has_tomatoes(self) -> bool:
        return any("T" in row for row in self.grid) or any("tomato" in o for o in self.orders)

    def recipe_value(self, ingredients: tuple[str, ...]) -> int:
        """Base value of a recipe (before the order check), as overcooked-ai's ``Recipe.value``."""
        key = tuple(sorted(ingredients))
        if self.recipe_values is not None and key in self.orders:
            return self.recipe_values[self.orders.index(key)]
        return self.delivery_reward

    def recipe_time(self, ingredients: tuple[str, ...]) -> int:
        key = tuple(sorted(ingredients))
        if self.recipe_times is not None and key in self.orders:
            return self.recipe_times[self.orders.index(key)]
        return self.cook_time

    def delivery_value(self, ingredients: tuple[str, ...]) -> int:
        """Sparse reward for delivering this soup: 0 if it is not an order, doubled for bonus orders."""
        key = tuple(sorted(ingredients))
        if key not in self.orders:
            return 0
        value = self.recipe_value(key)
        return self.order_bonus * value if key in self.bonus_orders else value

    def reference_params(self) -> dict[str, Any]:
        """The parameters overcooked-ai's ``OvercookedGridworld.from_grid`` needs for this layout."""
        params: dict[str, Any] = {
            "start_all_orders": [{"ingredients": list(o)} for o in self.orders],
            "start_bonus_orders": [{"ingredients": list(o)} for o in self.bonus_orders],
            "old_dynamics": self.dynamics == "old",
            "order_bonus": self.order_bonus,
        }
        if self.recipe_values is not None:
            params["recipe_values"] = list(self.recipe_values)
        else:
            params["delivery_reward"] = self.delivery_reward
        if self.recipe_times is not None:
            params["recipe_times"] = list(self.recipe_times)
        else:
            params["cook_time"] = self.cook_time
        return params


def _fail(path: str, msg: str) -> LayoutError:
    return LayoutError(f"{path}: {msg}")


def validate_grid(rows: list[str], path: str) -> None:
    """Check a grid; raise one LayoutError naming the file, row and column of the first problem."""
    if not rows:
        raise _fail(path, "field 'grid': the grid is empty")
    width = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != width:
            raise _fail(path, f"field 'grid', row {r + 1}: ragged grid, row has {len(row)} tiles, "
                              f"row 1 has {width} (column {min(len(row), width) + 1} is where they differ)")
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch not in TILES:
                raise _fail(path, f"field 'grid', row {r + 1}, column {c + 1}: unknown tile {ch!r}; "
                                  f"allowed tiles are {', '.join(repr(t) for t in TILES)}")
    height = len(rows)
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            on_border = r in (0, height - 1) or c in (0, width - 1)
            if on_border and ch in " 12":
                raise _fail(path, f"field 'grid', row {r + 1}, column {c + 1}: open border, the outer "
                                  f"ring must be non-floor tiles (X, O, T, P, D, S), found {ch!r}")
    flat = "".join(rows)
    for tile, what in (("P", "pot"), ("D", "dish dispenser"), ("S", "serving tile")):
        if tile not in flat:
            raise _fail(path, f"field 'grid': no {what} ('{tile}') in the grid; a layout needs at least one")
    if "O" not in flat and "T" not in flat:
        raise _fail(path, "field 'grid': no ingredient dispenser ('O' or 'T') in the grid")
    starts = [(r + 1, c + 1, ch) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch in "12"]
    if sorted(ch for _, _, ch in starts) != ["1", "2"]:
        where = ", ".join(f"{ch!r} at row {r}, column {c}" for r, c, ch in starts) or "none"
        raise _fail(path, f"field 'grid': need exactly two start tiles, one '1' and one '2'; found {where}")


def _orders(raw: Any, path: str, fld: str, dynamics: str) -> tuple[tuple[str, ...], ...]:
    if not isinstance(raw, list):
        raise _fail(path, f"field '{fld}': expected a list of orders, each a list of ingredients")
    out = []
    for i, order in enumerate(raw):
        if isinstance(order, dict):  # overcooked-ai style {"ingredients": [...]}
            order = order.get("ingredients")
        if not isinstance(order, (list, tuple)) or not order:
            raise _fail(path, f"field '{fld}[{i}]': expected a non-empty list of ingredients")
        for ing in order:
            if ing not in INGREDIENTS:
                raise _fail(path, f"field '{fld}[{i}]': unknown ingredient {ing!r}; allowed: "
                                  f"{', '.join(INGREDIENTS)}")
        if len(order) > 3:
            raise _fail(path, f"field '{fld}[{i}]': an order has at most 3 ingredients, got {len(order)}")
        if dynamics == "old" and len(order) != 3:
            raise _fail(path, f"field '{fld}[{i}]': old dynamics cook only full pots, so every order "
                              f"needs exactly 3 ingredients, got {len(order)}")
        key = tuple(sorted(order))
        if key in out:
            raise _fail(path, f"field '{fld}[{i}]': duplicate order {list(order)}")
        out.append(key)
    return tuple(out)


def _int_list(raw: Any, n: int, path: str, fld: str) -> tuple[int, ...] | None:
    if raw is None:
        return None
    if not isinstance(raw, list) or len(raw) != n or not all(isinstance(v, int) and v >= 0 for v in raw):
        raise _fail(path, f"field '{fld}': expected a list of {n} non-negative integers (one per order)")
    return tuple(raw)


def layout_from_dict(data: Any, path: str, default_name: str) -> Layout:
    """Build and validate a Layout from the fields of a layout file."""
    if not isinstance(data, dict):
        raise _fail(path, "expected a mapping with at least the fields 'grid' and 'orders'")
    extra = {"start_all_orders", "start_bonus_orders", "rew_shaping_params", "old_dynamics"}
    unknown = sorted(str(k) for k in set(data) - _FIELDS - extra)
    if unknown:
        raise _fail(path, f"unknown field {unknown[0]!r}; allowed fields: {', '.join(sorted(_FIELDS))}")
    grid = data.get("grid")
    if isinstance(grid, str):
        grid = [line.strip() for line in grid.strip("\n").split("\n")]
    if not isinstance(grid, list) or not all(isinstance(r, str) for r in grid):
        raise _fail(path, "field 'grid': expected a list of strings, one per row")
    validate_grid(grid, path)
    dynamics = data.get("dynamics", "old" if data.get("old_dynamics", True) else "new")
    if dynamics not in DYNAMICS:
        raise _fail(path, f"field 'dynamics': {dynamics!r} is not one of {', '.join(DYNAMICS)}")
    raw_orders = data.get("orders", data.get("start_all_orders"))
    if raw_orders is None:
        raise _fail(path, "field 'orders': missing; list the recipes that pay, e.g. [[onion, onion, onion]]")
    orders = _orders(raw_orders, path, "orders", dynamics)
    if not orders:
        raise _fail(path, "field 'orders': at least one order is needed")
    bonus = _orders(data.get("bonus_orders", data.get("start_bonus_orders")) or [], path, "bonus_orders", dynamics)
    for i, b in enumerate(bonus):
        if b not in orders:
            raise _fail(path, f"field 'bonus_orders[{i}]': {list(b)} is not one of the orders")
    flat = "".join(grid)
    for i, order in enumerate(orders):
        for ing, tile in (("onion", "O"), ("tomato", "T")):
            if ing in order and tile not in flat:
                raise _fail(path, f"field 'orders[{i}]': needs {ing}s but the grid has no '{tile}' dispenser")
    scalars = {}
    for key, default in (("cook_time", 20), ("delivery_reward", 20), ("order_bonus", 2)):
        v = data.get(key, default)
        if not isinstance(v, int) or v < 0:
            raise _fail(path, f"field '{key}': expected a non-negative integer, got {v!r}")
        scalars[key] = v
    aliases = data.get("aliases") or []
    if not isinstance(aliases, list) or not all(isinstance(a, str) for a in aliases):
        raise _fail(path, "field 'aliases': expected a list of names")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise _fail(path, "field 'name': expected a non-empty string")
    return Layout(
        name=name, grid=tuple(grid), orders=orders,
        recipe_values=_int_list(data.get("recipe_values"), len(orders), path, "recipe_values"),
        recipe_times=_int_list(data.get("recipe_times"), len(orders), path, "recipe_times"),
        bonus_orders=bonus, dynamics=dynamics, aliases=tuple(aliases),
        paper_name=data.get("paper_name"), source=str(data.get("source", path)), **scalars,
    )


def load_layout_file(path: str | Path) -> Layout:
    """Read a user layout file (our YAML or overcooked-ai's ``.layout`` dict literal) and validate it.

    The file is read as UTF-8 text of at most 1 MiB, YAML with the toolkit's one loader
    (:func:`concordctl.fileio.read_yaml`); every problem is one LayoutError naming the file."""
    from concordctl.fileio import MAX_SPEC_BYTES, parse_yaml, read_text

    p = Path(path)
    try:
        text = read_text(p, "layout file", MAX_SPEC_BYTES)
        if not text.strip():
            raise LayoutError(f"{p}: the layout file is empty; a layout needs at least the fields 'grid' and 'orders'")
        if p.suffix == ".layout":
            try:
                data = ast.literal_eval(text)
            except ValueError:  # a name, a call, an operator: only literals are read, nothing is run
                raise LayoutError(f"{p}: not a Python dict literal (overcooked-ai's .layout format: only "
                                  "strings, numbers, lists and dicts; nothing in the file is run)") from None
            except (SyntaxError, TypeError, MemoryError, RecursionError) as exc:
                raise LayoutError(f"{p}: cannot parse the file ({exc.__class__.__name__}: {exc})") from None
        else:
            data = parse_yaml(text, str(p), "layout file")
    except LayoutError:
        raise
    except ConcordError as exc:
        raise LayoutError(str(exc)) from None
    return _register(layout_from_dict(data, str(p), p.stem), p)


# Layout files read in this process, by their layout's name: a zoo entry or a stream names a file's
# layout by its name (``ok/script-onion``), and the engines look the name up here.
_FROM_FILES: dict[str, Layout] = {}


def _same(a: Layout, b: Layout) -> bool:
    from dataclasses import replace

    return replace(a, source="", aliases=(), paper_name=None) == replace(b, source="", aliases=(), paper_name=None)


def _register(lay: Layout, path: Path) -> Layout:
    """Make a layout file's layout known by its name (the last file read of that name wins), unless a
    built-in layout has the name: the file's layout then stays known by its path only."""
    reg, alias = _registry(), aliases()
    builtin = reg.get(lay.name) or reg.get(alias.get(lay.name, ""))
    if builtin is not None:
        return builtin if _same(lay, builtin) else lay
    _FROM_FILES[lay.name] = lay
    return lay


def by_name(lay: Layout, path: str | Path) -> Layout:
    """``lay`` (read from ``path``) if its name finds it, as zoo ids and streams name it; a LayoutError
    naming the file and its ``name`` field if the name belongs to another layout (a built-in one)."""
    known = get_layout(lay.name) if lay.name in _registry() or lay.name in aliases() or lay.name in _FROM_FILES \
        else None
    if known is None or not _same(lay, known):
        raise LayoutError(f"{path}: field 'name': {lay.name!r} is the name of a built-in layout with another grid "
                          "or recipes; give the file's layout a name of its own (its 'name' field, or the file name)")
    return known


@functools.lru_cache(maxsize=None)
def _registry() -> dict[str, Layout]:
    from concordctl.fileio import read_yaml

    out = {}
    for f in sorted(LAYOUT_DIR.glob("*.yaml")):
        lay = layout_from_dict(read_yaml(f, "layout file"), str(f), f.stem)
        out[lay.name] = lay
    return out


def layout_names() -> list[str]:
    """Names of the built-in layouts (aliases not included)."""
    return list(_registry())


def aliases() -> dict[str, str]:
    return {a: lay.name for lay in _registry().values() for a in lay.aliases}


LAYOUTS = _registry  # a callable registry: LAYOUTS() -> {name: Layout}


def get_layout(layout: str | Path | Layout) -> Layout:
    """A built-in layout by name or alias, a layout file by path, or the layout of a file read before
    in this process by its name."""
    if isinstance(layout, Layout):
        return layout
    reg = _registry()
    key = str(layout)
    if key in reg:
        return reg[key]
    alias = aliases()
    if key in alias:
        return reg[alias[key]]
    if key in _FROM_FILES:
        return _FROM_FILES[key]
    if Path(key).suffix in (".yaml", ".yml", ".layout") or Path(key).is_file() or "/" in key:
        return load_layout_file(key)
    names = ", ".join(sorted(reg) + sorted(alias))
    raise LayoutError(f"unknown layout {key!r}; built-in layouts: {names} (or give a path to a layout file)")
