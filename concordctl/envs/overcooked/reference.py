"""Adapter to the executable reference: the PyPI ``overcooked`` package (a fork of overcooked-ai).

Used by the parity tests and by ``concordctl env bench``.  The package is an optional dependency
(the ``test`` extra); importing this module without it raises a clear error.

Note: the reference configures its ``Recipe`` class globally, so build the reference mdp of a
layout right before stepping it (``reference_mdp`` does that each call).
"""

from __future__ import annotations

from concordctl.errors import ConcordError
from concordctl.envs.overcooked.layouts import Layout, get_layout

# layouts the package ships under another name (its own ``counter_circuit`` is a different grid)
SHIPPED = {
    "cramped_room": "cramped_room",
    "coordination_ring": "coordination_ring",
    "asymmetric_advantages": "asymmetric_advantages",
    "forced_coordination": "forced_coordination",
    "counter_circuit": "counter_circuit_o_1order",
}


def _import():
    try:
        from overcooked.mdp import overcooked_mdp as m
        from overcooked.mdp.actions import Action
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConcordError("the reference package `overcooked` is not installed; "
                           "pip install 'concordctl[test]'") from exc
    return m, Action


def reference_mdp(layout: str | Layout):
    """The reference ``OvercookedGridworld`` for a layout.

    Built-in layouts that the package ships are loaded with ``from_layout_name`` (so the check is
    against the package's own files); the others with ``from_grid`` and our orders, values and times.
    """
    m, _ = _import()
    lay = get_layout(layout)
    params = lay.reference_params()
    if lay.name in SHIPPED and _is_builtin(lay) and params["old_dynamics"]:
        return m.OvercookedGridworld.from_layout_name(SHIPPED[lay.name], old_dynamics=True)
    return m.OvercookedGridworld.from_grid(list(lay.grid), base_layout_params={"layout_name": lay.name},
                                           params_to_overwrite=params)


def _is_builtin(lay: Layout) -> bool:
    from concordctl.envs.overcooked.layouts import LAYOUTS
    return LAYOUTS().get(lay.name) == lay


def actions(indices) -> list:
    """Reference joint action (a tuple of its Action values) from two action indices."""
    _, Action = _import()
    return tuple(Action.INDEX_TO_ACTION[int(i)] for i in indices)


def state_from_dict(d: dict):
    m, _ = _import()
    return m.OvercookedState.from_dict(d)


def event_types() -> list[str]:
    m, _ = _import()
    return list(m.EVENT_TYPES)
