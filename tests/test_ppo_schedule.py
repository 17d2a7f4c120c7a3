"""The PPO trainer's entropy-bonus schedule (zoo builds)."""

import json

import pytest

from concordctl.zoo import ppo


def test_entropy_weight_follows_its_schedule_and_is_constant_without_one():
    cfg = ppo.PPOConfig(total_steps=1000, entropy_coef=0.01, entropy_schedule=((0.0, 0.2), (0.5, 0.05), (1.0, 0.01)))
    assert cfg.entropy_at(0) == pytest.approx(0.2)
    assert cfg.entropy_at(250) == pytest.approx(0.125)
    assert cfg.entropy_at(500) == pytest.approx(0.05)
    assert cfg.entropy_at(1000) == pytest.approx(0.01)
    assert cfg.entropy_at(5000) == pytest.approx(0.01)  # held at the last point
    assert ppo.PPOConfig(entropy_coef=0.03).entropy_at(123) == 0.03


def test_a_schedule_survives_the_json_of_provenance_and_snapshots():
    cfg = ppo.budget_config("default", entropy_schedule=((0.0, 0.2), (0.5, 0.05), (1.0, 0.01)))
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d == cfg.to_dict()  # what a snapshot's key is compared with after a round trip
    again = ppo.PPOConfig(**{**d, "hidden": tuple(d["hidden"]),
                             "entropy_schedule": tuple(tuple(p) for p in d["entropy_schedule"])})
    assert again == cfg


def test_the_trainer_records_the_weight_it_used():
    cfg = ppo.PPOConfig(envs_per_member=4, rollout=20, total_steps=80 * 4, eval_every=10, eval_episodes=1, horizon=40,
                        entropy_schedule=((0.0, 0.3), (1.0, 0.0)))
    _, res, _ = ppo.train_population("cramped_room", 1, cfg, seed=1)
    used = [c["entropy_coef"] for c in res[0].curve]
    assert used == pytest.approx([0.3, 0.225, 0.15, 0.075])
