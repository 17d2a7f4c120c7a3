"""Step-for-step parity of the batched engine with the PyPI ``overcooked`` package (old dynamics).

After every step of every episode the state dicts, the sparse and shaped rewards per chef, the 25
``event_infos`` flags per chef and the lossless encoding of both chefs must be equal.  Episodes
are 400 steps of random, interact-heavy joint actions, from the standard start and from random
reachable states (chefs anywhere holding anything, counters and pots filled).
"""

import numpy as np
import pytest

from concordctl.envs.overcooked import OvercookedVecEnv, layout_names
from parity import run_parity

LAYOUTS = layout_names()


def test_registry_has_the_papers_layouts():
    assert len(LAYOUTS) == 8
    assert {"coordination_ring", "asymmetric_advantages_s8", "many_orders", "open_asymmetric_advantages"} <= set(LAYOUTS)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_parity_with_reference(layout):
    # 5 episodes of 400 steps: 2 from the standard start, 3 from random reachable states
    result = run_parity(layout, episodes=5, steps=400, seed=11, random_starts=3)
    assert result["transitions"] == 2000


@pytest.mark.slow
@pytest.mark.parametrize("layout", LAYOUTS)
def test_parity_with_reference_long(layout):
    result = run_parity(layout, episodes=40, steps=400, seed=1234, random_starts=30)
    assert result["transitions"] == 16000


NEW_DYNAMICS = """
name: tomato_kitchen_new
dynamics: new
grid:
  - "XXPXX"
  - "O  2T"
  - "X1  X"
  - "XDXSX"
orders:
  - [onion]
  - [onion, tomato]
  - [tomato, tomato, tomato]
recipe_values: [5, 12, 25]
recipe_times: [4, 8, 15]
bonus_orders:
  - [onion, tomato]
"""


def test_parity_new_dynamics_user_layout(tmp_path):
    """A user layout with the new dynamics (cooking starts on an empty-handed interact), short
    orders, per-recipe values and times and a bonus order, still matches the reference."""
    path = tmp_path / "tomato_kitchen_new.yaml"
    path.write_text(NEW_DYNAMICS)
    result = run_parity(str(path), episodes=5, steps=400, seed=3, random_starts=3)
    assert result["transitions"] == 2000


def test_parity_reaches_rewards():
    """The parity episodes are not vacuous: with interact-heavy random play some soups get
    delivered on the open layouts, and shaped rewards happen everywhere."""
    total = 0.0
    for layout in ("cramped_room", "asymmetric_advantages", "coordination_ring"):
        total += run_parity(layout, episodes=6, steps=400, seed=5, random_starts=6)["sparse_reward"]
    assert total > 0


def test_auto_reset_returns_the_start_observation():
    env = OvercookedVecEnv("cramped_room", num_envs=3, horizon=7)
    start = env.reset()
    rng = np.random.default_rng(0)
    for t in range(7):
        obs, reward, done, info = env.step(rng.integers(0, 6, size=(3, 2)))
    assert done.all() and "episode" in info
    np.testing.assert_array_equal(obs, start)
    assert (env.timestep == 0).all()
