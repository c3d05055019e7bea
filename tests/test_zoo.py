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
