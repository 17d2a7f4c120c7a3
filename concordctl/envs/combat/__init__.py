"""SMAC-like combat: unit types, maps (3m, 4m, 2s1z, 2z1s), the batched simulator and its PettingZoo view."""

from concordctl.envs.combat.engine import ACTION_NAMES, CombatVecEnv, action_name  # noqa: F401
from concordctl.envs.combat.maps import MAPS, CombatMap, get_map, is_combat_map, map_names  # noqa: F401
from concordctl.envs.combat.units import UNIT_TYPES, UnitType  # noqa: F401


def parallel_env(map_name: str = "3m", **kwargs):
    """A PettingZoo ParallelEnv: a thin view over the simulator with one battle."""
    from concordctl.envs.combat.pettingzoo_env import CombatParallelEnv

    return CombatParallelEnv(map_name=map_name, **kwargs)
