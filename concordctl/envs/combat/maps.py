"""The combat maps: which units fight on each side, which ally units the AI agents control and
which the (human-like) teammates control, and the episode limit.

The paper (sec. 4.2, App. C.1) trains its AI agents "to continually coordinate with single (maps
3m and 2s1z) or multiple (map 4m) human-like teammates", in a section on several AI agents with
several teammates; so 3m and 2s1z have two AI units and one teammate unit, and 4m two AI units and
a pair of teammate units (its streams pair teammates: P&P, P&E, E&E).  On the mixed maps the AI
agents hold the two units of the same type and the teammate the odd one.

Name of the mixed map: sec. 4.2 writes 2s1z; Fig. 10, Table 2, Table 8 and Fig. 17 write 2z1s,
and App. C.1 defines it: "2z1s indicates 2 zealots and 1 stalkers".  Both are registered:
``2s1z`` (2 stalkers and 1 zealot per side, as the issue asks) and ``2z1s`` (1 stalker and 2
zealots per side, the paper's definition).

Episode limits: SMAC's registry (``smac/env/starcraft2/maps/smac_maps.py``) has 3m at 60 steps;
it has neither 4m nor 2s1z / 2z1s.  4m takes 3m's 60 (SMAC's marine maps: 3m 60, 5m_vs_6m 70,
8m 120) and the stalker-and-zealot maps take 2s3z's 120.

Ally units are ordered as SMAC orders them (by unit type, stalkers before zealots), enemies the
same way.  Allies start in a column around (8, 16), enemies around (24, 16) (SMAX's team centres
on a 32 x 32 map), 1.5 apart, with a uniform jitter of +-0.5 on each coordinate per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

from concordctl.errors import ConcordError
from concordctl.envs.combat.units import MAP_SIZE, TYPE_ORDER, UNIT_TYPES


@dataclass(frozen=True)
class CombatMap:
    name: str
    allies: tuple[str, ...]
    enemies: tuple[str, ...]
    ai_units: tuple[int, ...]
    teammate_units: tuple[int, ...]
    episode_limit: int
    limit_source: str
    paper_name: str = ""
    description: str = ""
    width: float = MAP_SIZE
    height: float = MAP_SIZE
    ally_centre: tuple[float, float] = (8.0, 16.0)
    enemy_centre: tuple[float, float] = (24.0, 16.0)
    spacing: float = 1.5
    jitter: float = 0.5

    @property
    def n_allies(self) -> int:
        return len(self.allies)

    @property
    def n_enemies(self) -> int:
        return len(self.enemies)

    @property
    def n_actions(self) -> int:
        """SMAC's action count: no-op, stop, 4 moves, one attack per enemy."""
        return 6 + self.n_enemies

    @property
    def unit_types(self) -> tuple[str, ...]:
        """The distinct unit types of the map in SMAC's order (the order of the type bits)."""
        present = set(self.allies) | set(self.enemies)
        return tuple(t for t in TYPE_ORDER if t in present)

    @property
    def unit_type_bits(self) -> int:
        """SMAC's ``unit_type_bits``: 0 on single-type maps (3m), else one bit per type (2s3z: 2)."""
        n = len(self.unit_types)
        return n if n > 1 else 0

    @property
    def shield_bits_ally(self) -> int:
        """SMAC's ``shield_bits_ally``: 1 for a Protoss team (units with shields)."""
        return int(any(UNIT_TYPES[t].shield > 0 for t in self.allies))

    @property
    def shield_bits_enemy(self) -> int:
        return int(any(UNIT_TYPES[t].shield > 0 for t in self.enemies))

    @property
    def max_reward(self) -> float:
        """SMAC's ``max_reward``: every enemy's health and shield, 10 per kill, 200 for the win."""
        hs = sum(UNIT_TYPES[t].health + UNIT_TYPES[t].shield for t in self.enemies)
        return hs + 10.0 * self.n_enemies + 200.0

    def composition(self, side: str = "allies") -> str:
        """``"3 marines"``, ``"2 stalkers, 1 zealot"``."""
        units = self.allies if side == "allies" else self.enemies
        parts = []
        for t in TYPE_ORDER:
            n = units.count(t)
            if n:
                parts.append(f"{n} {t}{'s' if n > 1 else ''}")
        return ", ".join(parts)


def _check(m: CombatMap) -> CombatMap:
    roles = sorted(m.ai_units + m.teammate_units)
    assert roles == list(range(m.n_allies)), f"{m.name}: every ally unit is either an AI agent or a teammate"
    assert list(m.allies) == sorted(m.allies, key=TYPE_ORDER.index), f"{m.name}: allies in SMAC order"
    return m


_MAPS = {m.name: _check(m) for m in (
    CombatMap("3m", allies=("marine",) * 3, enemies=("marine",) * 3, ai_units=(0, 1), teammate_units=(2,),
              episode_limit=60, limit_source="SMAC registry", paper_name="3m",
              description="3 marines against 3 marines; 2 AI agents and 1 teammate"),
    CombatMap("4m", allies=("marine",) * 4, enemies=("marine",) * 4, ai_units=(0, 1), teammate_units=(2, 3),
              episode_limit=60, limit_source="not in SMAC; 3m's", paper_name="4m",
              description="4 marines against 4 marines; 2 AI agents and a pair of teammates"),
    CombatMap("2s1z", allies=("stalker", "stalker", "zealot"), enemies=("stalker", "stalker", "zealot"),
              ai_units=(0, 1), teammate_units=(2,), episode_limit=120, limit_source="not in SMAC; 2s3z's",
              paper_name="2s1z (sec. 4.2)",
              description="2 stalkers and 1 zealot a side; the AI agents hold the stalkers, the teammate the zealot"),
    CombatMap("2z1s", allies=("stalker", "zealot", "zealot"), enemies=("stalker", "zealot", "zealot"),
              ai_units=(1, 2), teammate_units=(0,), episode_limit=120, limit_source="not in SMAC; 2s3z's",
              paper_name="2z1s (App. C.1: 2 zealots, 1 stalker)",
              description="1 stalker and 2 zealots a side; the AI agents hold the zealots, the teammate the stalker"),
)}


def MAPS() -> dict[str, CombatMap]:
    """The built-in combat maps by name."""
    return dict(_MAPS)


def map_names() -> list[str]:
    return list(_MAPS)


def is_combat_map(name: object) -> bool:
    return isinstance(name, CombatMap) or (isinstance(name, str) and name in _MAPS)


def get_map(name: str | CombatMap) -> CombatMap:
    if isinstance(name, CombatMap):
        return name
    if name in _MAPS:
        return _MAPS[name]
    raise ConcordError(f"unknown combat map {name!r}; built-in maps: {', '.join(_MAPS)}")
