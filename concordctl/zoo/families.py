"""The env families a stream can play: Overcooked and combat, one entry each in :data:`FAMILIES`.

This is the one place that says how the families differ.  A stream spec's ``env.family`` names an
entry, and every stage asks the entry rather than the family's name: ``streams`` checks the env
fields and the tasks with it (its layouts or maps, whether layouts come from files, the default
episode limit, how many teammates a task holds), resolves zoo ids with it and prints its build
command; ``runs`` loads the teammates, makes the learner's team env and plans the steps per
teammate with it; ``evaluation`` loads the matrix's teammates with it; ``env list`` lists its
layouts or maps; ``train`` and ``play`` read its flags.  A new family is one :class:`EnvFamily`
subclass here and its line in :data:`FAMILIES`, beside its engine under ``concordctl/envs/`` and a
team env with the interface of :class:`concordctl.learners.teamenv.OvercookedTeamEnv`
(docs/extending.md, "An env family").

It sits on the zoo's floor (tests/test_floors.py), the lowest that holds what its entries import:
the engines, the teammates' store and play, the learners' team envs and the zoo build's costs.
Those are imported inside the methods, so importing this module (as ``streams`` does) imports
neither torch nor an engine.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from concordctl.errors import ConcordError

#: the layouts of the 2019 human data (Overcooked), on which ``eval.extra`` defaults to ``[human]``
HUMAN_LAYOUTS = ("cramped_room", "asymmetric_advantages", "coordination_ring", "forced_coordination",
                 "counter_circuit")
LAYOUT_FILE_SUFFIXES = (".yaml", ".yml", ".layout")


class UnknownFamily(ConcordError):
    """A family name that is not in :data:`FAMILIES`; the message names the allowed ones."""


class EnvFieldError(ConcordError):
    """A bad field of a spec's ``env`` (``field``: its dotted path, ``message``: what is wrong);
    ``streams`` reports it as a StreamError naming the file and the field."""

    def __init__(self, field: str, message: str):
        super().__init__(f"field {field!r}: {message}")
        self.field, self.message = field, message


@dataclass(frozen=True)
class Listing:
    """A family's table in ``concordctl env list``: title, caption, columns (name, whether the cells
    may wrap), one row of texts per layout or map, and the ``--json`` records."""

    title: str
    caption: str
    columns: tuple[tuple[str, bool], ...]
    rows: list[tuple[str, ...]]
    records: list[dict[str, Any]]


@dataclass(frozen=True)
class EnvFamily:
    """One env family.  The fields are what the stages read as data; the methods, overridden by
    each family, are what they ask it to do.  ``spec`` is a :class:`concordctl.streams.StreamSpec`
    (resolved where teams are loaded)."""

    name: str  # the spec's env.family
    title: str  # as the messages write it ("Overcooked", "combat")
    default_horizon: int | None = None  # env.horizon when the spec gives none (None: the spec must)
    horizon_example: str = ""  # for the missing-horizon message ("60 for 3m")
    layout_files: bool = False  # env.layout / env.layout_file may be the path of a layout file
    # a task is a combination of policies, one per teammate unit: one policy may hold several units
    # of a task and play in several tasks, and a stream holds each combination once (False: each
    # teammate appears once in a stream)
    combinations: bool = False
    human_layouts: tuple[str, ...] = ()  # layouts with a held-out human proxy (eval.extra: human)
    quick_builds: bool = False  # its teammates come from `zoo build --budget`, whose quick budget is for tests
    browser_game: bool = False  # `concordctl play` has a browser game of it

    # -- the stream spec --------------------------------------------------------------------------
    def layouts(self) -> list[str]:
        """The names of its built-in layouts or maps."""
        raise NotImplementedError

    def layout_missing(self) -> str:
        """What to write when the spec names no ``env.layout``."""
        return f"name a {self.title} layout: {', '.join(self.layouts())}"

    def check_layout(self, layout: str, layout_file: str | None) -> tuple[str, str | None]:
        """The canonical layout name and layout file of the spec's ``env.layout`` and ``env.layout_file``
        (``layout_file`` is None unless :attr:`layout_files`); raises :class:`EnvFieldError`."""
        if layout not in self.layouts():
            raise EnvFieldError("env.layout", f"unknown {self.title} layout {layout!r}; allowed: "
                                f"{', '.join(self.layouts())}")
        return layout, None

    def task_error(self, layout: str, ids: tuple[str, ...]) -> tuple[str, str] | None:
        """What is wrong with a task of these zoo ids on ``layout`` (the field's suffix after the task's
        path, and the message), or None."""
        return None

    def zoo_layout(self, recorded: str) -> str:
        """The layout a zoo record's ``provenance.layout`` names, as the spec names it."""
        return recorded

    def build_hint(self, spec) -> str:
        """``build it with `<the command that builds the stream's teammates>` ...``."""
        raise NotImplementedError

    # -- the teammates and the learner's env -------------------------------------------------------
    def load_team(self, spec, zoo_path: Path):
        """The stream's teammates as the team env takes them (task i's are member i)."""
        raise NotImplementedError

    def eval_team(self, spec, extra_ids: Sequence[str]):
        """The matrix's teammates: the stream's tasks, then the extra zoo ids; returns the team and
        the rows' ids."""
        raise NotImplementedError

    def make_env(self, spec, team, num_envs: int, seed: int):
        """The learner's team env (interface of :class:`concordctl.learners.teamenv.OvercookedTeamEnv`)."""
        raise NotImplementedError

    def planned_task_steps(self, spec) -> int:
        """The env steps a run trains on each teammate for the spec's ``steps_per_teammate``: the
        budget itself where episodes end at different times (combat's battles: the run trains the
        budget plus less than one battle)."""
        return spec.steps_per_teammate

    def budget_note(self, spec) -> str | None:
        """One line saying how the trained steps differ from the asked budget (None when they do not)."""
        return None

    # -- concordctl env list ----------------------------------------------------------------------
    def listing(self) -> Listing:
        raise NotImplementedError


def _is_layout_file(name: str) -> bool:
    return Path(name).suffix in LAYOUT_FILE_SUFFIXES or "/" in name or "\\" in name


def _zoo_policies(zoo, ids: Sequence[str], where: Path) -> None:
    for i in ids:
        if i not in zoo:
            raise ConcordError(f"{where}: no policy {i!r} (teammates outside the stream must be zoo policies)")


# ------------------------------------------------------------------------------------------ Overcooked
@dataclass(frozen=True)
class Overcooked(EnvFamily):
    """Two chefs: the learner's and one teammate, on a layout of concordctl.envs.overcooked; every
    episode runs the whole horizon."""

    def layouts(self) -> list[str]:
        from concordctl.envs.overcooked.layouts import LAYOUTS

        return list(LAYOUTS())

    def layout_missing(self) -> str:
        return "name an Overcooked layout (see `concordctl env list`)"

    def _layout(self, name: str, where: str) -> str:
        """The canonical name of a built-in layout or alias, or of the layout in a layout file
        (relative paths are relative to the working directory, as the zoo's)."""
        from concordctl.envs.overcooked.layouts import LayoutError, by_name, get_layout, load_layout_file

        try:
            return (by_name(load_layout_file(name), name) if _is_layout_file(name) else get_layout(name)).name
        except LayoutError as exc:
            raise EnvFieldError(where, str(exc)) from None

    def check_layout(self, layout: str, layout_file: str | None) -> tuple[str, str | None]:
        if layout_file is not None and (not isinstance(layout_file, str) or not layout_file):
            raise EnvFieldError("env.layout_file", "expected the path of an Overcooked layout file")
        if layout_file is None and _is_layout_file(layout):
            return self._layout(layout, "env.layout"), layout
        if layout_file is not None:
            name = self._layout(layout_file, "env.layout_file")
            if name != layout:
                raise EnvFieldError("env.layout_file", f"{layout_file} holds the layout {name!r}, not {layout!r}")
            return layout, layout_file
        return self._layout(layout, "env.layout"), None

    def task_error(self, layout: str, ids: tuple[str, ...]) -> tuple[str, str] | None:
        if len(ids) != 1:
            return ".ids", f"an Overcooked task has exactly one teammate (two chefs), got {len(ids)}"
        return None

    def zoo_layout(self, recorded: str) -> str:
        if recorded:
            try:
                from concordctl.envs.overcooked.layouts import get_layout

                if "/" not in recorded and Path(recorded).suffix not in LAYOUT_FILE_SUFFIXES:
                    return get_layout(recorded).name
            except ConcordError:
                pass
        return recorded

    def build_hint(self, spec) -> str:
        """The `zoo build` of the members the tasks name or select, with its expected time
        ("build it with `...` (about 34 min on ...)")."""
        from concordctl.zoo import budget_costs

        mep = hsp = 0
        by_id = {"mep": 0, "hsp": 0}  # members that explicit ids need (mep-7: 8)
        bc_groups = 0  # the group proxies that explicit ids need (bc-g3: --bc-groups 4)
        sp_ok = scripted = bc = False
        for t in spec.tasks:
            ids = getattr(t, "ids", None)
            if ids is None and t.kind:  # a selector
                n = t.count or 1
                if "mep" in t.kind or "sp" in t.kind:
                    mep += n
                    sp_ok = sp_ok or "sp" in t.kind
                elif "hsp" in t.kind:
                    hsp += n
                scripted = scripted or "scripted" in t.kind
                bc = bc or "bc" in t.kind
            elif ids is not None:  # ids as zoo build names them: <layout>/<member>/<checkpoint>
                for x in ids:
                    parts = x.split("/")
                    member = parts[1] if len(parts) in (2, 3) else x
                    scripted = scripted or member.startswith("script-")
                    bc = bc or member.startswith("bc-") or member == "h-proxy"
                    g = re.fullmatch(r"bc-gp?(\d+)", member)  # fresh (bc-g) or fine-tuned (bc-gp)
                    if g:
                        bc_groups = max(bc_groups, int(g.group(1)) + 1)
                    m = re.fullmatch(r"(mep|hsp|sp)-(\d+)", member)
                    if m:
                        kind = "hsp" if m.group(1) == "hsp" else "mep"
                        by_id[kind] = max(by_id[kind], int(m.group(2)) + 1)
                        sp_ok = sp_ok or m.group(1) == "sp"
        mep, hsp = max(mep, by_id["mep"]), max(hsp, by_id["hsp"])
        if mep == 1 and not sp_ok:
            mep = 2  # `--mep 1` stores a self-play member (kind sp), not kind mep
        budget = spec.zoo_budget or "default"
        opts = (f" --mep {mep}" if mep else "") + (f" --hsp {hsp}" if hsp else "")
        opts += (" --scripted" if scripted else "") + (" --bc-human" if bc else "")
        opts += f" --bc-groups {bc_groups}" if bc_groups else ""
        if mep or hsp or bc:  # the BC proxies' training has budgets too (quick is for tests)
            opts += f" --budget {budget}"
        if opts:
            opts += self._out_option(spec)
        cmd = f"build it with `concordctl zoo build --layout {spec.env.layout_file or spec.env.layout}{opts or ' ...'}`"
        if mep or hsp:
            seconds = budget_costs.build_seconds(mep, hsp, budget)
            cmd += f" ({budget_costs.duration(seconds)} on {budget_costs.MEASURED_ON})"
        elif bc:
            cmd += f" ({budget_costs.BC_DURATION} on {budget_costs.MEASURED_ON})"
        elif scripted:
            cmd += " (seconds)"
        return cmd

    def human_proxy_hint(self, spec) -> str:
        """The command that adds the layout's held-out human proxy (``<layout>/h-proxy/final``) to the
        zoo the spec reads."""
        return f"concordctl zoo build --layout {spec.env.layout} --bc-human --budget default{self._out_option(spec)}"

    def _out_option(self, spec) -> str:
        """`` --out <the spec's zoo>`` where `zoo build` would write elsewhere without it, else ``""``."""
        return f" --out {spec.zoo}" if Path(spec.zoo) != self.default_zoo(spec) else ""

    @staticmethod
    def default_zoo(spec) -> Path | None:
        """The file `zoo build --layout` writes without `--out` (None for a layout file's layout)."""
        from concordctl.zoo.build import default_zoo

        if spec.env.layout_file:
            return None
        try:
            from concordctl.envs.overcooked import get_layout

            return default_zoo(get_layout(spec.env.layout).name)
        except ConcordError:
            return default_zoo(spec.env.layout)

    def load_team(self, spec, zoo_path: Path):
        from concordctl.teammates.play import Team
        from concordctl.teammates.store import Zoo

        with Zoo(zoo_path) as zoo:
            records = []
            for task in spec.tasks:
                if len(task.ids) != 1:
                    raise ConcordError(f"stream {spec.name!r}: task {task.label!r} has {len(task.ids)} teammates; "
                                       "Overcooked tasks have exactly one")
                records.append(zoo.policy(task.ids[0]))
        return Team.from_records(records)

    def eval_team(self, spec, extra_ids: Sequence[str]):
        from concordctl.teammates.play import Team
        from concordctl.teammates.store import Zoo

        ids = [t.ids[0] for t in spec.tasks] + list(extra_ids)
        with Zoo(spec.zoo) as zoo:
            recs = []
            for i in ids:
                _zoo_policies(zoo, [i], spec.zoo)
                rec = zoo.policy(i)
                if i in extra_ids and rec.layout != spec.env.layout:
                    raise ConcordError(f"{spec.zoo}: {i!r} plays {rec.layout!r}, the stream plays {spec.env.layout!r}")
                recs.append(rec)
        return Team.from_records(recs), ids

    def make_env(self, spec, team, num_envs: int, seed: int):
        from concordctl.learners.teamenv import OvercookedTeamEnv

        return OvercookedTeamEnv(spec.env.layout, num_envs, spec.env.horizon, team, seed=seed)

    def planned_task_steps(self, spec) -> int:
        """A run learns from whole episodes, and the last iteration of a teammate rolls out only as
        many episodes as the budget still needs: every episode runs the whole horizon, so that is
        exactly the budget when it is a multiple of the horizon, and the budget rounded up to whole
        episodes otherwise."""
        budget, T = spec.steps_per_teammate, spec.env.horizon
        return -(-budget // T) * T

    def budget_note(self, spec) -> str | None:
        planned, budget, T = self.planned_task_steps(spec), spec.steps_per_teammate, spec.env.horizon
        if planned != budget:
            return (f"{budget:,} steps per teammate is not a whole number of {T}-step episodes: training "
                    f"{planned:,} ({planned // T} episodes) per teammate")
        return None

    def listing(self) -> Listing:
        from concordctl.envs.overcooked.layouts import LAYOUTS

        def orders(lay) -> str:
            parts = []
            for o in lay.orders:
                counts = "+".join(f"{o.count(i)}{i[0]}" for i in ("onion", "tomato") if o.count(i))
                parts.append(f"{counts} {lay.delivery_value(o)}/{lay.recipe_time(o)}")
            return "\n".join(parts)

        lays = list(LAYOUTS().values())
        return Listing(
            title="Overcooked layouts", caption="orders: ingredients (o onion, t tomato) points/cook ticks",
            columns=(("name", False), ("aliases", False), ("size", False), ("orders", False), ("in the paper", True)),
            rows=[(lay.name, ", ".join(lay.aliases), f"{lay.width}x{lay.height}", orders(lay), lay.paper_name or "")
                  for lay in lays],
            records=[{"name": lay.name, "aliases": list(lay.aliases), "width": lay.width, "height": lay.height,
                      "dynamics": lay.dynamics, "paper_name": lay.paper_name, "orders": [list(o) for o in lay.orders],
                      "family": self.name} for lay in lays])


# ---------------------------------------------------------------------------------------------- combat
@dataclass(frozen=True)
class Combat(EnvFamily):
    """SMAC-like battles (concordctl.envs.combat): the learner's AI units beside one policy per
    teammate unit; battles end at different times."""

    def layouts(self) -> list[str]:
        from concordctl.envs.combat.maps import map_names

        return map_names()

    def layout_missing(self) -> str:
        return f"name a combat map: {', '.join(self.layouts())}"

    def check_layout(self, layout: str, layout_file: str | None) -> tuple[str, str | None]:
        if layout not in self.layouts():
            raise EnvFieldError("env.layout", f"unknown combat map {layout!r}; allowed: {', '.join(self.layouts())}")
        return layout, None

    def task_error(self, layout: str, ids: tuple[str, ...]) -> tuple[str, str] | None:
        from concordctl.envs.combat.maps import get_map

        units = get_map(layout).teammate_units
        if len(ids) != len(units):
            return "", (f"{len(ids)} teammate(s), but map {layout} has {len(units)} teammate unit(s) "
                        f"(ally {', '.join(map(str, units))}); give one zoo id per unit")
        return None

    def build_hint(self, spec) -> str:
        return f"build it with `concordctl zoo build-combat --map {spec.env.layout}`"

    def load_team(self, spec, zoo_path: Path):
        from concordctl.learners.combat_team import CombatTeam
        from concordctl.teammates.store import Zoo

        with Zoo(zoo_path) as zoo:
            return CombatTeam.from_records([[zoo.policy(i) for i in task.ids] for task in spec.tasks],
                                           spec.env.layout, f"stream {spec.name!r}")

    def eval_team(self, spec, extra_ids: Sequence[str]):
        """Each task's tuple of policies; an extra teammate is a ``+``-joined tuple of zoo ids, one
        per teammate unit (``4m/dop-0/poor+4m/dop-0/expert``)."""
        from concordctl.learners.combat_team import CombatTeam
        from concordctl.teammates.store import Zoo

        groups = [list(t.ids) for t in spec.tasks] + [x.split("+") for x in extra_ids]
        with Zoo(spec.zoo) as zoo:
            recs = []
            for g in groups:
                _zoo_policies(zoo, g, spec.zoo)
                recs.append([zoo.policy(i) for i in g])
        team = CombatTeam.from_records(recs, spec.env.layout, f"stream {spec.name!r}")
        return team, ["+".join(g) for g in groups]

    def make_env(self, spec, team, num_envs: int, seed: int):
        from concordctl.learners.combat_team import CombatTeamEnv

        return CombatTeamEnv(spec.env.layout, num_envs, spec.env.horizon, team, seed=seed)

    def budget_note(self, spec) -> str | None:
        return (f"battles end at different times: each teammate trains {spec.steps_per_teammate:,} env steps plus "
                "the rest of the last battles (less than one battle per env more)")

    def listing(self) -> Listing:
        from concordctl.envs.combat.engine import CombatVecEnv
        from concordctl.envs.combat.maps import MAPS

        def units(m, which) -> str:
            types = {m.allies[i] for i in which}
            kind = next(iter(types)) if len(types) == 1 else "mixed"
            return ", ".join(str(i) for i in which) + f" ({kind}{'s' if len(which) > 1 and kind != 'mixed' else ''})"

        def record(m) -> dict[str, Any]:
            e = CombatVecEnv(m, num_envs=1, obs=False)
            return {"name": m.name, "aliases": [], "family": self.name, "width": m.width, "height": m.height,
                    "allies": list(m.allies), "enemies": list(m.enemies), "ai_units": list(m.ai_units),
                    "teammate_units": list(m.teammate_units), "episode_limit": m.episode_limit,
                    "limit_source": m.limit_source, "n_actions": m.n_actions, "obs_dim": e.obs_dim,
                    "state_dim": e.state_dim, "max_reward": m.max_reward, "paper_name": m.paper_name}

        maps = list(MAPS().values())
        return Listing(
            title="Combat maps (SMAC-like, against a scripted enemy)",
            caption="AI agents, teammates: ally unit indices; the enemies mirror the allies",
            columns=(("name", False), ("units a side", True), ("AI agents", False), ("teammates", False),
                     ("limit", False), ("in the paper", True)),
            rows=[(m.name, m.composition(), units(m, m.ai_units), units(m, m.teammate_units), str(m.episode_limit),
                   m.paper_name) for m in maps],
            records=[record(m) for m in maps])


# ------------------------------------------------------------------------------------------ the registry
FAMILIES: dict[str, EnvFamily] = {f.name: f for f in (
    Overcooked(name="overcooked", title="Overcooked", default_horizon=400, layout_files=True,
               human_layouts=HUMAN_LAYOUTS, quick_builds=True, browser_game=True),
    # no default episode limit: the spec must say (FACTS 5: 3m 60)
    Combat(name="combat", title="combat", horizon_example="60 for 3m", combinations=True),
)}


DEFAULT_FAMILY = "overcooked"  # a spec's env.family when it names none


def get_family(name: object) -> EnvFamily:
    """The entry of ``name``; :class:`UnknownFamily` (naming the allowed families) for any other."""
    if not isinstance(name, str) or name not in FAMILIES:
        raise UnknownFamily(f"{name!r} is not a known family; allowed: {', '.join(FAMILIES)}")
    return FAMILIES[name]


def human_data_layouts() -> tuple[str, ...]:
    """Every family's layouts with human data, in registry order."""
    return tuple(x for f in FAMILIES.values() for x in f.human_layouts)
