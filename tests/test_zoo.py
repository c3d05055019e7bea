"""The shipped zoo model: present, verified, loadable, and described by its card."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vqbet_cli.models.policy import zoo_root


def shipped(name: str):
    folder = zoo_root() / name
    if not (folder / "policy").is_dir():
        pytest.fail(f"zoo:{name} is missing from {folder}")
    return folder


def act_in_env(name: str, steps: int = 5):
    """The zoo model's actions for its first steps of its environment, seed 100000."""
    import vqbet_cli
    from vqbet_cli.envs import make_env

    policy = vqbet_cli.load_policy(f"zoo:{name}")
    env = make_env(policy.env)
    obs, _ = env.reset(seed=100000)
    policy.reset()
    actions = []
    for _ in range(steps):
        actions.append(policy.act(obs))
        obs, *_ = env.step(actions[-1])
    return policy, np.stack(actions)


@pytest.fixture(scope="module")
def pusht_zoo():
    return shipped("pusht")


def test_zoo_pusht_loads_and_acts_in_pixels(pusht_zoo) -> None:
    policy, actions = act_in_env("pusht")
    assert (policy.env, policy.obs_dim, policy.action_dim, policy.chunk) == ("pusht", 20, 2, 5)
    assert actions.shape == (5, 2) and np.all((actions > -50) & (actions < 560))


def test_zoo_pusht_card_names_its_commands_and_evaluations(pusht_zoo) -> None:
    card = json.loads((pusht_zoo / "card.json").read_text())
    assert card["env"] == "pusht"
    assert any("vqbet train" in c for c in card["commands"])
    assert card["eval"]["episodes"] >= 50 and card["eval"]["seed0"] == 100000
    assert card["training"]["seconds"] <= 3600


@pytest.fixture(scope="module")
def kitchen_zoo():
    return shipped("kitchen")


def test_zoo_kitchen_loads_and_acts_in_joint_velocities(kitchen_zoo) -> None:
    policy, actions = act_in_env("kitchen")
    assert (policy.env, policy.obs_dim, policy.action_dim, policy.chunk) == ("kitchen", 30, 9, 1)
    assert actions.shape == (5, 9) and np.all(np.abs(actions) <= 1.5)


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


@pytest.mark.parametrize("name", ["pusht", "blockpush", "kitchen"])
def test_every_shipped_artefact_matches_its_manifest(name: str) -> None:
    from vqbet_cli.zoo_verify import verify_model

    checks = verify_model(shipped(name))
    assert {check.folder for check in checks} >= {"tokenizer", "policy", "card.json", "eval"}
    assert [problem for check in checks for problem in check.problems] == []
