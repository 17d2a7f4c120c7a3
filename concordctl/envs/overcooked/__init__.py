"""Overcooked: layouts, the batched engine, encodings, the PettingZoo view and the 2019 human data."""

from concordctl.envs.overcooked.engine import (  # noqa: F401
    ACTION_NAMES,
    EVENT_NAMES,
    HSP_EVENT_NAMES,
    HSP_OLD_EVENT_NAMES,
    LOSSLESS20_CHANNELS,
    LOSSLESS_CHANNELS,
    OvercookedVecEnv,
)
from concordctl.envs.overcooked.layouts import (  # noqa: F401
    LAYOUTS,
    Layout,
    LayoutError,
    get_layout,
    layout_names,
    load_layout_file,
)


def parallel_env(layout: str = "coordination_ring", horizon: int = 400, **kwargs):
    """A PettingZoo ParallelEnv: a thin view over the engine with one env."""
    from concordctl.envs.overcooked.pettingzoo_env import OvercookedParallelEnv

    return OvercookedParallelEnv(layout=layout, horizon=horizon, **kwargs)
