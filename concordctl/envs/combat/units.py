"""Unit types and the simulator's physical constants.

StarCraft II cannot be installed here, so the numbers are those of the public re-implementations,
which take them from Liquipedia's Legacy of the Void unit statistics (values at the "faster" game
speed, seconds of real time).  One consistent set is used: SMAClite's (``uoe-agents/smaclite``,
``smaclite/env/units/unit_type.py``), because it keeps what SMAC's units have and JaxMARL's SMAX
drops (shields, armour, the zealot's two blows per attack, the stalker's bonus against armoured
targets), and all its times are at the same game speed.

======== ====== ====== ====== ====== ======= ====== ======== ===== ===== ====== ========
unit     health shield armour damage attacks range  cooldown speed sight radius SMAC max
                                                    (s)                         cooldown
======== ====== ====== ====== ====== ======= ====== ======== ===== ===== ====== ========
marine   45     0      0      6      1       5      0.61     3.15  9     0.375  15
stalker  80     80     1      13 +5* 1       6      1.34     4.13  10    0.625  35
zealot   100    50     1      8      2       0.1**  0.86     3.15  9     0.5    22
======== ====== ====== ====== ====== ======= ====== ======== ===== ===== ====== ========

\\* +5 against armoured targets (the stalker itself; marines and zealots are light).
\\** melee: SMAClite's ``MELEE_ATTACK_RANGE``.  Ranges are edge to edge, as in SC2 and SMAClite: a
unit reaches a target whose centre is within ``range + own radius + target radius``.

Where SMAX (FACTS 5) differs: marine damage 9 (SC2's is 6), stalker cooldown 1.87 (the value at
"normal" speed; every other SMAX time is at "faster"), zealot range 2 centre to centre with one
blow of 8, no shields (stalker 160 and zealot 150 health), no armour.  The radii (SMAClite's
``size / 2``) equal SMAX's.  The "SMAC max cooldown" (in game loops) is SMAC's
``unit_max_cooldown``, by which SMAC normalises the weapon cooldown in its state.

Time: a SMAC step is ``step_mul = 8`` game loops and SC2 runs 22.4 loops per second at "faster"
speed, so the simulator advances in 8 ticks of 1/22.4 s per step (SMAX and SMAClite use 8 ticks of
1/16 s; a marine's cooldown of 0.61 s is then 13.7 loops, as SMAC's max of 15 suggests).
Shields regenerate 2 per second after 10 s without damage (SMAClite's ``SHIELD_REGEN`` and shield
cooldown).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TICKS_PER_STEP = 8          # SMAC's step_mul: game loops per environment step
TICK_SECONDS = 1.0 / 22.4   # one game loop at "faster" speed
LOOPS_PER_SECOND = 22.4
SHOOT_RANGE = 6.0           # SMAC's unit_shoot_range: attack j is available within this distance
SIGHT_RANGE_SMAC = 9.0      # SMAC's unit_sight_range (here each unit type has its own, below)
MOVE_AMOUNT = 2.0           # SMAC's move_amount; a move is feasible if the point move_amount / 2 away is on the map
SHIELD_REGEN_DELAY = 10.0   # seconds without damage before shields regenerate (SMAClite)
SHIELD_REGEN_RATE = 2.0     # shield points per second (SMAClite)
MAP_SIZE = 32.0             # SMAC's small maps and SMAX: 32 x 32


@dataclass(frozen=True)
class UnitType:
    name: str
    short: str
    health: float
    shield: float
    armour: float
    damage: float
    attacks: int
    range: float
    cooldown: float
    speed: float
    sight: float
    radius: float
    smac_max_cooldown: float
    armoured: bool
    bonus_vs_armoured: float = 0.0
    source: str = field(default="SMAClite unit_type.py (Liquipedia LotV)", compare=False)

    def damage_against(self, target: "UnitType") -> float:
        """Damage of one blow against ``target`` before shields and armour."""
        return self.damage + (self.bonus_vs_armoured if target.armoured else 0.0)


UNIT_TYPES: dict[str, UnitType] = {
    "marine": UnitType("marine", "m", health=45, shield=0, armour=0, damage=6, attacks=1, range=5,
                       cooldown=0.61, speed=3.15, sight=9, radius=0.375, smac_max_cooldown=15, armoured=False),
    "stalker": UnitType("stalker", "s", health=80, shield=80, armour=1, damage=13, attacks=1, range=6,
                        cooldown=1.34, speed=4.13, sight=10, radius=0.625, smac_max_cooldown=35, armoured=True,
                        bonus_vs_armoured=5),
    "zealot": UnitType("zealot", "z", health=100, shield=50, armour=1, damage=8, attacks=2, range=0.1,
                       cooldown=0.86, speed=3.15, sight=9, radius=0.5, smac_max_cooldown=22, armoured=False),
}
# SMAC's order of unit types within a team (by SC2 unit id: stalkers before zealots); type bits
# of a map with several types follow it
TYPE_ORDER = ("marine", "stalker", "zealot")


def damage_matrix(types: list[str] | tuple[str, ...]) -> np.ndarray:
    """``[U, U]`` damage of one blow of unit i against unit j (before shields and armour)."""
    return np.array([[UNIT_TYPES[a].damage_against(UNIT_TYPES[b]) for b in types] for a in types], dtype=np.float64)
