"""The shipped zoo model: present, verified, loadable, and described by its card."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vqbet_cli.models.policy import zoo_root


@pytest.fixture(scope="module")
def pusht_zoo():
    folder = zoo_root() / "pusht"
    if not (folder / "policy").is_dir():
        pytest.fail(f"zoo:pusht is missing from {folder}")
    return folder


def test_zoo_pusht_loads_and_acts_in_pixels(pusht_zoo) -> None:
    import vqbet_cli
    from vqbet_cli.envs import make_env

    policy = vqbet_cli.load_policy("zoo:pusht")
    assert (policy.env, policy.obs_dim, policy.action_dim, policy.chunk) == ("pusht", 20, 2, 5)
    env = make_env("pusht")
    obs, _ = env.reset(seed=100000)
    policy.reset()
    for _ in range(5):
        action = policy.act(obs)
        assert action.shape == (2,) and np.all((action > -50) & (action < 560))
        obs, *_ = env.step(action)


def test_zoo_pusht_card_names_its_commands_and_evaluations(pusht_zoo) -> None:
    card = json.loads((pusht_zoo / "card.json").read_text())
    assert card["env"] == "pusht"
    assert any("vqbet train" in c for c in card["commands"])
    assert card["eval"]["episodes"] >= 50 and card["eval"]["seed0"] == 100000
    assert card["training"]["seconds"] <= 3600


@pytest.fixture(scope="module")
def kitchen_zoo():
    folder = zoo_root() / "kitchen"
    if not (folder / "policy").is_dir():
        pytest.fail(f"zoo:kitchen is missing from {folder}")
    return folder


def test_zoo_kitchen_loads_and_acts_in_joint_velocities(kitchen_zoo) -> None:
    import vqbet_cli
    from vqbet_cli.envs import make_env

    policy = vqbet_cli.load_policy("zoo:kitchen")
    assert (policy.env, policy.obs_dim, policy.action_dim, policy.chunk) == ("kitchen", 30, 9, 1)
    env = make_env("kitchen")
    obs, _ = env.reset(seed=100000)
    policy.reset()
    for _ in range(5):
        action = policy.act(obs)
        assert action.shape == (9,) and np.all(np.abs(action) <= 1.5)
        obs, *_ = env.step(action)


def test_zoo_kitchen_card_names_its_commands_and_evaluation(kitchen_zoo) -> None:
    card = json.loads((kitchen_zoo / "card.json").read_text())
    assert card["env"] == "kitchen"
    assert any("vqbet data collect --env kitchen" in c for c in card["commands"])
    assert any("vqbet train" in c for c in card["commands"])
    assert card["eval"]["episodes"] == 100 and card["eval"]["seed0"] == 100000


def test_zoo_kitchen_card_meets_the_shipping_bar(kitchen_zoo) -> None:
    # zoo:kitchen ships only at 3 of 4 tasks with task orders within 25% of the data's entropy.
    from vqbet_cli.evaluate.stats import metric_mean

    evaluation = json.loads((kitchen_zoo / "card.json").read_text())["eval"]
    assert metric_mean(evaluation["tasks_mean"]) >= 3.0
    data_bits = evaluation["data_entropy_bits_matched"]
    assert abs(evaluation["entropy_bits"] - data_bits) <= 0.25 * data_bits
