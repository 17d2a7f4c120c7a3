"""The 2019 human-human Overcooked trials (Carroll et al. 2019), loaded safely.

The trials ship as two pandas pickles inside the ``overcooked-ai==1.1.0`` sdist
(``overcooked_ai_py/data/human_data/clean_{train,test}_trials.pickle``). That package's Python code
does not import under numpy 2, so the files are located with ``importlib.util.find_spec`` (which
does not execute a top-level package) and read with a restricted unpickler that only resolves
pandas/numpy classes and a short list of harmless standard-library names.

Each recorded state is in the old JavaScript-game format::

    {"players": [{"position", "orientation", "held_object"?}],
     "objects": {"x,y": {"name", "position", "state"?}}, "order_list", "pot_explosion"}

where a soup's ``state`` is ``[soup_type, n_ingredients, cook_time]``. :func:`convert_legacy_state`
turns it into the dict format of the PyPI ``overcooked`` package's ``OvercookedState.to_dict()``,
which is what the project's engine accepts in ``set_state_dicts``. The JavaScript game kept counting
a finished soup's cook time (values such as 87 occur); it is capped at the cook time (20).
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import io
import pathlib
import pickle
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from concordctl.errors import ConcordError

__all__ = [
    "HUMAN_LAYOUTS",
    "SPLITS",
    "REWARD_FACTOR",
    "COOK_TIME",
    "HumanGame",
    "UnsafePickleError",
    "action_index",
    "canonical_state",
    "convert_legacy_state",
    "describe_difference",
    "human_data_path",
    "load_frame",
    "load_games",
    "replay",
    "safe_load_pickle",
]

#: our layout name -> the data's ``layout_name``
HUMAN_LAYOUTS: dict[str, str] = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymmetric_advantages",
    "coordination_ring": "coordination_ring",
    "forced_coordination": "random0",
    "counter_circuit": "random3",
}
_DATA_TO_OURS = {v: k for k, v in HUMAN_LAYOUTS.items()}

SPLITS = ("train", "test")

#: the data pays 5 per delivered soup where the Python game pays 20
REWARD_FACTOR = 4

#: onion-soup cook time of the old dynamics
COOK_TIME = 20

_INSTALL_HINT = "pip install 'concordctl[test]'  (brings overcooked-ai==1.1.0 and pandas)"

# overcooked-ai action order: NORTH, SOUTH, EAST, WEST, STAY, INTERACT
_MOTION_TO_INDEX = {(0, -1): 0, (0, 1): 1, (1, 0): 2, (-1, 0): 3, (0, 0): 4}
INTERACT_INDEX = 5

_ORIENTATIONS = {(0, -1), (0, 1), (1, 0), (-1, 0)}


# --------------------------------------------------------------------------------------------
# locating the files
# --------------------------------------------------------------------------------------------


def _overcooked_ai_dir() -> pathlib.Path:
    """The installed ``overcooked_ai_py`` package folder, found without importing it."""
    try:
        spec = importlib.util.find_spec("overcooked_ai_py")
    except (ImportError, ValueError):  # ValueError: in sys.modules with __spec__ None
        spec = None
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    if not locations:
        raise ConcordError(
            "The 2019 human-human Overcooked data needs the overcooked-ai package, which is not "
            f"installed: {_INSTALL_HINT}"
        )
    return pathlib.Path(locations[0])


def human_data_path(split: str) -> pathlib.Path:
    """Path of ``clean_{split}_trials.pickle`` in the installed overcooked-ai package."""
    if split not in SPLITS:
        raise ConcordError(f"unknown human-data split {split!r}; allowed: {', '.join(SPLITS)}")
    path = _overcooked_ai_dir() / "data" / "human_data" / f"clean_{split}_trials.pickle"
    if not path.is_file():
        raise ConcordError(
            f"human-data file {path} is missing from the installed overcooked-ai package; "
            f"reinstall it: {_INSTALL_HINT}"
        )
    return path


# --------------------------------------------------------------------------------------------
# restricted unpickling
# --------------------------------------------------------------------------------------------


class UnsafePickleError(ConcordError, pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list."""


# What a data pickle may reference. pandas/numpy globals must pass three checks:
#  1. the module is under pandas/numpy but not in a sub-package with file/eval machinery, and the
#     name is a plain (undotted, non-dunder) name not on the deny list;
#  2. the resolved object is defined in pandas/numpy (its ``__module__``), and is not a module;
#  3. it is a class (other than file-backed ones), a ufunc, a non-callable constant (e.g. pandas.NA)
#     or a function whose name marks it as a pickle reconstructor (``_reconstruct``,
#     ``_new_Index``, ``__pyx_unpickle_*``, ``_unpickle_block``, ...). Any other function
#     (``pandas.read_csv``, ``numpy.savetxt``, ``pandas.eval``) is refused.
# Standard-library globals are allowed by exact name only.
_ALLOWED_PACKAGES = ("pandas", "numpy")
_DENIED_SUBPACKAGES = (
    "pandas.io",
    "pandas.core.computation",
    "pandas.testing",
    "pandas._testing",
    "pandas.util",
    "pandas.plotting",
    "pandas.api",
    "pandas.conftest",
    "numpy.testing",
    "numpy.lib.npyio",
    "numpy.lib._npyio_impl",
    "numpy.lib.format",
    "numpy.lib._datasource",
    "numpy.f2py",
    "numpy.distutils",
    "numpy.ctypeslib",
    "numpy._pytesttester",
)
_DENIED_NAMES = frozenset(
    {
        "eval", "exec", "compile", "open", "load", "loads", "save", "savez", "savez_compressed",
        "savetxt", "fromfile", "fromregex", "tofile", "memmap", "genfromtxt", "loadtxt",
        "read_pickle", "to_pickle", "system", "getattr", "setattr", "delattr", "__import__",
        "import_module", "HDFStore", "ExcelWriter", "ExcelFile", "DataSource", "NpzFile",
    }
)
_DENIED_CLASS_SUFFIXES = ("Writer", "Reader", "Store", "File")  # file-backed pandas classes
_RECONSTRUCTOR_NAMES = frozenset({"scalar", "_frombuffer", "new_block", "new_block_2d"})
_ALLOWED_STDLIB: dict[str, frozenset[str]] = {
    "builtins": frozenset(
        {
            "object", "bool", "int", "float", "complex", "str", "bytes", "bytearray", "list",
            "tuple", "dict", "set", "frozenset", "slice", "range", "NotImplemented", "Ellipsis",
        }
    ),
    "copyreg": frozenset({"_reconstructor"}),
    "collections": frozenset({"OrderedDict", "defaultdict", "deque", "Counter"}),
    "datetime": frozenset({"datetime", "date", "time", "timedelta", "timezone", "tzinfo"}),
    "_codecs": frozenset({"encode"}),
}
_ALLOWED_ORIGINS = frozenset(_ALLOWED_PACKAGES)


def _in_denied_subpackage(module: str) -> bool:
    return any(module == d or module.startswith(d + ".") for d in _DENIED_SUBPACKAGES)


def _allowed_global(module: str, name: str) -> bool:
    """Check 1 (before anything is imported)."""
    if not module or not name or "." in name:  # dotted names would let attribute walks escape
        return False
    if module in _ALLOWED_STDLIB:
        return name in _ALLOWED_STDLIB[module]
    if module.split(".", 1)[0] not in _ALLOWED_PACKAGES or _in_denied_subpackage(module):
        return False
    if name.startswith("__") and not name.startswith("__pyx_unpickle_"):  # e.g. __builtins__
        return False
    return name not in _DENIED_NAMES


def _is_reconstructor_name(name: str) -> bool:
    low = name.lower()
    return (
        "unpickle" in low
        or "reconstruct" in low
        or name.startswith("_new_")
        or name in _RECONSTRUCTOR_NAMES
    )


def _numpy2_module(module: str) -> str:
    """numpy>=2 moved ``numpy.core`` to ``numpy._core``; resolve there directly (no warning)."""
    if module == "numpy.core" or module.startswith("numpy.core."):
        candidate = "numpy._core" + module[len("numpy.core"):]
        try:
            if importlib.util.find_spec(candidate) is not None:
                return candidate
        except (ImportError, ValueError):
            pass
    return module


def _check_resolved(obj: Any, module: str, name: str) -> Any:
    """Checks 2 and 3 (on the object the global resolved to)."""
    import types

    def refuse(why: str):
        raise UnsafePickleError(f"refusing pickle global {module}.{name}: {why}")

    if module in _ALLOWED_STDLIB:
        return obj
    if isinstance(obj, types.ModuleType):
        refuse("it is a module")
    origin = getattr(obj, "__module__", None)
    if isinstance(origin, str) and (
        origin.split(".", 1)[0] not in _ALLOWED_ORIGINS or _in_denied_subpackage(origin)
    ):
        refuse(f"it is defined in {origin}")
    if isinstance(obj, type):
        if obj.__name__ in _DENIED_NAMES or obj.__name__.endswith(_DENIED_CLASS_SUFFIXES):
            refuse("file-backed class")
        return obj
    if isinstance(obj, np.ufunc) or not callable(obj):
        return obj
    if _is_reconstructor_name(name):
        return obj
    refuse("a function that is not a pickle reconstructor")


def _make_unpickler_class() -> type:
    try:  # pandas' compat unpickler maps renamed classes of old pandas versions
        from pandas.compat.pickle_compat import Unpickler as base  # type: ignore
    except Exception:  # pragma: no cover - very old/new pandas
        base = pickle.Unpickler
    # resolve with the plain (non-remapping) find_class of whichever pickle base we got
    raw_find_class = (
        pickle._Unpickler.find_class  # type: ignore[attr-defined]
        if issubclass(base, pickle._Unpickler)  # type: ignore[attr-defined]
        else pickle.Unpickler.find_class
    )

    class RestrictedUnpickler(base):  # type: ignore[misc, valid-type]
        """Unpickler whose ``find_class`` only resolves an allow-list of pandas/numpy globals."""

        def find_class(self, module: str, name: str) -> Any:  # noqa: D401
            if getattr(self, "proto", 4) < 3 and getattr(self, "fix_imports", True):
                # Python 2 names (__builtin__, copy_reg), mapped as pickle itself would
                import _compat_pickle

                if (module, name) in _compat_pickle.NAME_MAPPING:
                    module, name = _compat_pickle.NAME_MAPPING[(module, name)]
                elif module in _compat_pickle.IMPORT_MAPPING:
                    module = _compat_pickle.IMPORT_MAPPING[module]
            if not _allowed_global(module, name):
                raise UnsafePickleError(
                    f"refusing pickle global {module}.{name}: only pandas/numpy classes and a few "
                    "standard-library types may be loaded from a data file"
                )
            try:
                from pandas.compat.pickle_compat import _class_locations_map  # type: ignore

                module2, name2 = _class_locations_map.get((module, name), (module, name))
            except Exception:  # pragma: no cover
                module2, name2 = module, name
            module2 = _numpy2_module(module2)
            if not _allowed_global(module2, name2):
                raise UnsafePickleError(
                    f"refusing pickle global {module}.{name} (resolves to {module2}.{name2})"
                )
            return _check_resolved(raw_find_class(self, module2, name2), module2, name2)

    return RestrictedUnpickler


@functools.lru_cache(maxsize=1)
def _unpickler_class() -> type:
    return _make_unpickler_class()


def safe_load_pickle(source: str | pathlib.Path | bytes) -> Any:
    """Load a pandas pickle (a path, or the pickle's bytes) with the restricted unpickler."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    else:
        data = pathlib.Path(source).read_bytes()
    return _unpickler_class()(io.BytesIO(data)).load()


@functools.lru_cache(maxsize=len(SPLITS))
def _load_frame_cached(split: str):
    import pandas as pd

    frame = safe_load_pickle(human_data_path(split))
    if not isinstance(frame, pd.DataFrame):
        raise ConcordError(f"human-data file for split {split!r} is not a DataFrame")
    return frame


def load_frame(split: str = "train"):
    """The raw trials DataFrame of one split (cached per process; do not modify it in place)."""
    human_data_path(split)  # validates split and the install before touching the cache
    try:
        import pandas  # noqa: F401
    except ImportError as exc:  # pragma: no cover
        raise ConcordError(f"reading the human data needs pandas: {_INSTALL_HINT}") from exc
    return _load_frame_cached(split)


# --------------------------------------------------------------------------------------------
# conversion
# --------------------------------------------------------------------------------------------


def action_index(a: Any) -> int:
    """One recorded action (``[dx, dy]`` or ``"INTERACT"``) -> overcooked-ai action index."""
    if isinstance(a, str):
        if a.strip().lower() == "interact":
            return INTERACT_INDEX
        raise ConcordError(f"unknown action {a!r}")
    try:
        key = (int(a[0]), int(a[1]))
        if len(a) != 2:
            raise ValueError
    except (TypeError, ValueError, IndexError, KeyError) as exc:
        raise ConcordError(f"unknown action {a!r}") from exc
    if key not in _MOTION_TO_INDEX:
        raise ConcordError(f"unknown action {a!r}")
    return _MOTION_TO_INDEX[key]


def _pos(p: Sequence[Any]) -> tuple[int, int]:
    return (int(p[0]), int(p[1]))


def _convert_object(obj: Mapping[str, Any], position: tuple[int, int], cook_time_cap: int) -> dict:
    name = obj["name"]
    if name != "soup":
        return {"name": name, "position": position}
    if "state" in obj:  # legacy soup
        soup_type, n_ingredients, time = obj["state"]
        n_ingredients, time = int(n_ingredients), int(time)
        # as in the reference's legacy branch: time 0 = not cooking; at/after the cook time = done
        tick = -1 if time == 0 else min(time, cook_time_cap)
        ingredients = [{"name": str(soup_type), "position": position} for _ in range(n_ingredients)]
    else:  # already new-style
        tick = int(obj.get("cooking_tick", obj.get("_cooking_tick", -1)))
        ingredients = [{"name": i["name"], "position": position} for i in obj.get("_ingredients", [])]
    idle = tick < 0
    ready = (not idle) and tick >= cook_time_cap
    return {
        "name": "soup",
        "position": position,
        "_ingredients": ingredients,
        "cooking_tick": tick,
        "is_cooking": (not idle) and not ready,
        "is_ready": ready,
        "is_idle": idle,
        "cook_time": -1 if idle else cook_time_cap,
        "_cooking_tick": tick,
    }


def convert_legacy_state(d: Mapping[str, Any] | str, timestep: int = 0, cook_time_cap: int = COOK_TIME) -> dict:
    """A recorded (JavaScript-game) state -> ``overcooked`` ``OvercookedState.to_dict()`` format.

    ``d`` may be the dict or its ``repr`` string as stored in the pickles. Objects are listed sorted
    by position; a held object sits at its holder's position; soup cook counters are capped at
    ``cook_time_cap``.
    """
    if type(d) is str:
        d = ast.literal_eval(d)
    players = []
    for p in d["players"]:
        position = _pos(p["position"])
        orientation = _pos(p["orientation"])
        if orientation not in _ORIENTATIONS:
            raise ConcordError(f"bad orientation {orientation!r} in recorded state")
        held = p.get("held_object")
        players.append(
            {
                "position": position,
                "orientation": orientation,
                "held_object": None if held is None else _convert_object(held, position, cook_time_cap),
            }
        )
    raw_objects = d.get("objects", {})
    if isinstance(raw_objects, dict) or isinstance(raw_objects, Mapping):  # dict first: fast path
        raw_objects = list(raw_objects.values())
    objects = [_convert_object(o, _pos(o["position"]), cook_time_cap) for o in raw_objects]
    objects.sort(key=lambda o: o["position"])
    return {
        "players": players,
        "objects": objects,
        "bonus_orders": [],
        "all_orders": [{"ingredients": ("onion", "onion", "onion")}],
        "timestep": int(timestep),
    }


def _canonical_object(o: Mapping[str, Any]) -> tuple:
    position = _pos(o["position"])
    if o["name"] != "soup":
        return (str(o["name"]), position)
    tick = o.get("cooking_tick", o.get("_cooking_tick", -1))
    ingredients = tuple(sorted(str(i["name"]) for i in o.get("_ingredients", [])))
    return ("soup", position, ingredients, int(tick))


def canonical_state(d: Mapping[str, Any]) -> dict:
    """Order- and time-independent form of a to_dict-format state, for comparisons.

    ``{"players": ((position, orientation, held), ...), "objects": {position: object}}`` where an
    object is ``(name, position)`` or, for soups, ``("soup", position, sorted ingredient names,
    cooking_tick)``. Timestep, orders and the order of the objects list are dropped.
    """
    players = tuple(
        (
            _pos(p["position"]),
            _pos(p["orientation"]),
            None if p.get("held_object") is None else _canonical_object(p["held_object"]),
        )
        for p in d["players"]
    )
    raw = d.get("objects", [])
    if isinstance(raw, dict) or isinstance(raw, Mapping):
        raw = list(raw.values())
    objects = {}
    for o in raw:
        c = _canonical_object(o)
        objects[c[1]] = c
    return {"players": players, "objects": objects}


def describe_difference(expected: Mapping[str, Any], got: Mapping[str, Any]) -> str | None:
    """Short description of the first differing field of two states (None if they match)."""
    a, b = canonical_state(expected), canonical_state(got)
    if len(a["players"]) != len(b["players"]):
        return f"number of players: expected {len(a['players'])}, got {len(b['players'])}"
    for i, (pa, pb) in enumerate(zip(a["players"], b["players"])):
        for j, field_name in enumerate(("position", "orientation", "held_object")):
            if pa[j] != pb[j]:
                return f"players[{i}].{field_name}: expected {pa[j]}, got {pb[j]}"
    for pos in sorted(set(a["objects"]) | set(b["objects"])):
        oa, ob = a["objects"].get(pos), b["objects"].get(pos)
        if oa != ob:
            return f"objects at {pos}: expected {oa}, got {ob}"
    return None


# --------------------------------------------------------------------------------------------
# games
# --------------------------------------------------------------------------------------------


@dataclass
class HumanGame:
    """One recorded game: T transitions ``states[t] --actions[t]--> next_states[t]``."""

    layout: str
    data_layout_name: str
    split: str
    worker: int
    run: str
    grid: list[str]
    states: list[dict] = field(repr=False)
    next_states: list[dict] = field(repr=False)
    actions: np.ndarray = field(repr=False)  # [T, 2] int64
    rewards: np.ndarray = field(repr=False)  # [T] float, the data's reward (5 per soup)
    score: np.ndarray = field(repr=False)  # [T]

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def _resolve_layouts(layouts: Iterable[str] | str | None) -> list[str]:
    if layouts is None:
        return list(HUMAN_LAYOUTS)
    if isinstance(layouts, str):
        layouts = [layouts]
    out = []
    for name in layouts:
        if name not in HUMAN_LAYOUTS:
            raise ConcordError(
                f"no human data for layout {name!r}; allowed: {', '.join(HUMAN_LAYOUTS)}"
            )
        if name not in out:
            out.append(name)
    return out


def _game_blocks(frame) -> list[tuple[int, int]]:
    """[start, stop) row ranges of the games: maximal runs of equal (run, worker, layout_name)."""
    run = frame["run"].to_numpy()
    worker = frame["workerid_num"].to_numpy()
    layout = frame["layout_name"].to_numpy()
    n = len(frame)
    if n == 0:
        return []
    change = np.ones(n, dtype=bool)
    change[1:] = (run[1:] != run[:-1]) | (worker[1:] != worker[:-1]) | (layout[1:] != layout[:-1])
    starts = np.flatnonzero(change).tolist()
    return list(zip(starts, starts[1:] + [n]))


_PARSED_COLUMNS = ("state", "next_state", "joint_action", "layout")


@functools.lru_cache(maxsize=len(SPLITS))
def _parsed_columns(split: str) -> dict[str, Any]:
    """The frame's columns as arrays/lists, the string columns parsed with ``ast.literal_eval``.

    Cached per split next to the frame: parsing is most of the loading time. Equal strings (the
    next_state of a row is the state of the next one; idle stretches repeat) are parsed once and
    share one object, so the result is read-only by convention (the converter never mutates it).
    """
    frame = load_frame(split)
    memo: dict[str, Any] = {}

    def parse(value: Any) -> Any:
        if not isinstance(value, str):
            return value
        out = memo.get(value)
        if out is None:
            out = memo[value] = ast.literal_eval(value)
        return out

    columns: dict[str, Any] = {}
    for name in ("reward", "score", "layout_name", "workerid_num", "run"):
        columns[name] = frame[name].to_numpy()
    for name in _PARSED_COLUMNS:
        columns[name] = [parse(v) for v in frame[name].tolist()]
    return columns


def load_games(
    split: str = "train",
    layouts: Iterable[str] | str | None = None,
    cook_time_cap: int = COOK_TIME,
) -> list[HumanGame]:
    """All games of ``split`` on ``layouts`` (our names; None = all five), in file order."""
    wanted = _resolve_layouts(layouts)
    if int(cook_time_cap) < 1:
        raise ConcordError(f"cook_time_cap must be >= 1, got {cook_time_cap}")
    frame = load_frame(split)
    wanted_data = {HUMAN_LAYOUTS[name] for name in wanted}
    columns = _parsed_columns(split)
    games = []
    for start, stop in _game_blocks(frame):
        data_name = str(columns["layout_name"][start])
        if data_name not in wanted_data:
            continue
        states, next_states, actions = [], [], []
        for t, row in enumerate(range(start, stop)):
            states.append(convert_legacy_state(columns["state"][row], t, cook_time_cap))
            next_states.append(convert_legacy_state(columns["next_state"][row], t + 1, cook_time_cap))
            actions.append([action_index(a) for a in columns["joint_action"][row]])
        grid = columns["layout"][start]
        games.append(
            HumanGame(
                layout=_DATA_TO_OURS[data_name],
                data_layout_name=data_name,
                split=split,
                worker=int(columns["workerid_num"][start]),
                run=str(columns["run"][start]),
                grid=[str(r) for r in grid],
                states=states,
                next_states=next_states,
                actions=np.asarray(actions, dtype=np.int64).reshape(-1, 2),
                rewards=np.asarray(columns["reward"][start:stop], dtype=np.float64),
                score=np.asarray(columns["score"][start:stop], dtype=np.float64),
            )
        )
    return games


# --------------------------------------------------------------------------------------------
# replay against the project's engine
# --------------------------------------------------------------------------------------------


def _default_make_env(layout: str, num_envs: int, horizon: int = 400, seed: int = 0):
    from concordctl.envs.overcooked import OvercookedVecEnv

    return OvercookedVecEnv(layout, num_envs=num_envs, horizon=horizon, seed=seed)


def replay(
    games: Sequence[HumanGame],
    make_env: Callable[..., Any] | None = None,
) -> dict[str, dict]:
    """Replay every recorded transition through the engine, one batched step per layout.

    ``make_env(layout, num_envs=n, horizon=h)`` must return an env with ``set_state_dicts``,
    ``step`` and ``get_state_dicts`` (default: ``OvercookedVecEnv``). The horizon passed is the
    largest recorded timestep + 10, so no env reaches it inside the step.
    """
    if make_env is None:
        make_env = _default_make_env
    by_layout: dict[str, list[tuple[HumanGame, int]]] = {}
    for game in games:
        by_layout.setdefault(game.layout, []).extend((game, t) for t in range(len(game)))
    results: dict[str, dict] = {}
    for layout, transitions in by_layout.items():
        n = len(transitions)
        states = [g.states[t] for g, t in transitions]
        actions = np.stack([g.actions[t] for g, t in transitions]).astype(np.int64)
        horizon = max(int(s["timestep"]) for s in states) + 10
        env = make_env(layout, num_envs=n, horizon=horizon)
        env.set_state_dicts(states)
        _obs, reward, _done, _info = env.step(actions)
        got_states = env.get_state_dicts()
        reward = np.asarray(reward, dtype=np.float64)
        if reward.shape != (n,):
            raise ConcordError(f"engine returned rewards of shape {reward.shape}, expected ({n},)")
        if len(got_states) != n:
            raise ConcordError(f"engine returned {len(got_states)} states, expected {n}")
        states_matched = rewards_matched = 0
        first_mismatch = None
        for i, (game, t) in enumerate(transitions):
            diff = describe_difference(game.next_states[t], got_states[i])
            want_reward = float(game.rewards[t]) * REWARD_FACTOR
            reward_ok = bool(np.isclose(reward[i], want_reward))
            states_matched += diff is None
            rewards_matched += reward_ok
            if first_mismatch is None and (diff is not None or not reward_ok):
                what = diff if diff is not None else f"reward: expected {want_reward:g}, got {reward[i]:g}"
                first_mismatch = f"{game.split} worker {game.worker} {game.run} row {t}: {what}"
        results[layout] = {
            "transitions": n,
            "states_matched": states_matched,
            "rewards_matched": rewards_matched,
            "first_mismatch": first_mismatch,
        }
    return results
