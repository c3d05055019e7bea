"""The shipped zoo model: present, verified, loadable, and described by its card."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vqbet_cli.artifacts.zoo import zoo_root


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
    from vqbet_cli.stats import metric_mean

    evaluation = json.loads((kitchen_zoo / "card.json").read_text())["eval"]
    assert metric_mean(evaluation["tasks_mean"]) >= 3.0
    data_bits = evaluation["data_entropy_bits_matched"]
    assert abs(evaluation["entropy_bits"] - data_bits) <= 0.25 * data_bits


@pytest.mark.parametrize(
    "name", ["pusht", "blockpush", "kitchen", "pusht-image", "ur3blockpush", "driving"]
)
def test_every_shipped_artefact_matches_its_manifest(name: str) -> None:
    from vqbet_cli.artifacts.zoo_verify import verify_model

    checks = verify_model(shipped(name))
    assert {check.folder for check in checks} >= {"tokenizer", "policy", "card.json", "eval"}
    assert [problem for check in checks for problem in check.problems] == []


# Backfilled with `vqbet zoo add-data-side` from the shared PushT demos (docs/evaluation.md):
# every episode's turn and the 50 episodes the data-vs-policy plot draws.
PUSHT_DATA_OUTCOMES = {"clockwise": 86, "counter-clockwise": 115, "no turn": 5}


@pytest.mark.parametrize("name", ["pusht", "pusht-image"])
def test_zoo_pusht_models_carry_their_training_data_side(name: str, tmp_path) -> None:
    from collections import Counter

    import vqbet_cli
    from vqbet_cli.evaluate.packed_data import read_packed_data_side
    from vqbet_cli.evaluate.run import find_data_side

    folder = shipped(name) / "data_side"
    card = json.loads((shipped(name) / "card.json").read_text())
    packed, side = read_packed_data_side(folder)
    assert (packed.env, packed.fingerprint) == (card["env"], card["data_fingerprint"])
    assert dict(Counter(side.labels)) == PUSHT_DATA_OUTCOMES
    assert len(side.trajectories) == 50 and max(len(t.obs) for t in side.trajectories) <= 200
    assert sum(p.stat().st_size for p in folder.iterdir()) < 100_000
    # Where the training data is not, an evaluation compares with it.
    info = {**vqbet_cli.load_policy(f"zoo:{name}").info, "data": str(tmp_path / "gone.zarr")}
    notes: list[str] = []
    found = find_data_side(None, info, card["env"], notes.append)
    assert found is not None and found.labels == side.labels
    assert "packed with the model" in notes[-1]


# ----- regression pins: each zoo model's behaviour ------------------------------------------
# Both pins run float64 inference (named, not left to the default) and the model's own
# sampling (kitchen's sampling.yaml: temperature 0.7; pusht and blockpush: the default,
# temperature 1), sampling seed 0, each environment row drawing its codes from the stream
# its episode seed names, so the numbers are exact.

PIN_SEEDS = (100000, 100001)

# The actions (seed, step, action) of the first 4 closed-loop steps from env.reset(seed)
# for each of PIN_SEEDS, both run side by side; measured on the shipped models.
# fmt: off
PINNED_ACTIONS = {
    "pusht": [  # target pixel positions
        [[226.09154, 126.09336], [229.52933, 123.98906], [230.76883, 114.58176],
         [236.29041, 108.38744]],
        [[379.12085, 225.25238], [378.50034, 239.5685], [378.2543, 253.47736],
         [378.66943, 268.39169]],
    ],
    "pusht-image": [  # target pixel positions, from the frames and the agent position
        [[243.71373, 96.068123], [257.73645, 84.876923], [266.8909, 76.058113],
         [283.81271, 65.428108]],
        [[377.69135, 199.1225], [396.96689, 210.81262], [400.73111, 223.54889],
         [405.67264, 236.96094]],
    ],
    "blockpush": [  # pusher moves, metres
        [[-0.00047098825, 0.030102124], [0.0044733929, 0.030272074],
         [0.004398243, 0.031500347], [0.0029446795, 0.02916107]],
        [[-0.00038082188, 0.03038902], [-0.0022021323, 0.030352974],
         [-0.0051865061, 0.030275861], [-0.0094617363, 0.029380793]],
    ],
    "ur3blockpush": [  # moves of the effector's target, metres (10-step chunks averaged)
        [[0.0081402967, -0.0033138874], [0.0064153266, -0.0050978223],
         [0.0056816619, -0.0048465719], [0.0057651307, -0.0052551567]],
        [[0.0018075787, -0.0034085109], [0.0086941039, -0.0020211292],
         [0.0091455756, -0.002558585], [0.0085076177, -0.0035497621]],
    ],
    "kitchen": [  # joint velocities
        [
            [-0.32156003, 0.035117615, -0.24356931, -0.87974483, 0.058116689, 1.0030675,
             -0.41486663, -0.30061844, -0.23247415],
            [-0.51348931, -0.034687504, -0.32013023, -0.66068357, 0.087449469, 0.89395952,
             -0.27744815, -0.22533061, -0.19655864],
            [-0.6286692, -0.007611996, -0.37724, -0.59809846, 0.12149291, 0.98529321,
             -0.30081943, -0.14694011, -0.12917598],
            [-0.76863372, 0.026474284, -0.43237999, -0.51263082, 0.12814263, 0.99813616,
             -0.34424269, -0.084398299, -0.078832537],
        ],
        [
            [-0.99315602, -0.32633826, 0.36679649, 0.72246641, 0.2797505, 0.61113966,
             0.30332309, -0.070021845, -0.0047130417],
            [-1.0030687, -0.67586732, 0.26070777, 0.98637736, 0.043053202, -0.070776694,
             0.44114429, -0.011268399, 0.020625306],
            [-0.99914533, -0.8962326, 0.22596709, 0.99466062, -0.027095949, -0.032799371,
             0.49643964, 0.020023666, 0.01760127],
            [-0.99812245, -0.99615645, 0.13415675, 1.0007204, -0.14004177, -0.074206382,
             0.51664853, 0.01593275, 0.0056185061],
        ],
    ],
    "driving": [  # plans: six waypoints (x, y) in the ego frame, metres
        [[4.9980741, -0.00050454249, 9.9982214, -0.0012766635, 14.99977, -0.0045047258,
          20.005932, -0.0019286016, 24.990778, 0.00390527, 30.01581, -0.0020812559],
         [4.9986701, -9.9201578e-05, 10.000528, -0.0016272123, 15.000044, -0.0055926475,
          20.00584, -0.0032954512, 24.997662, 0.014135178, 29.998373, -0.11395804],
         [4.9942708, -0.0020782549, 9.8815079, 0.0045948364, 14.882933, 0.0034066574,
          19.722124, 0.0058731223, 24.707983, -0.014795907, 29.42186, -0.43755686],
         [4.9857335, -0.0010098129, 9.9758615, 0.00028538733, 14.966404, 0.041524947,
          19.984007, -0.048781723, 24.828129, -0.96004558, 29.195145, -3.4122927]],
        [[4.9997687, -0.001244329, 9.9985771, -0.0018669488, 14.996283, -0.0050785351,
          20.009777, 0.0030422655, 24.98934, 0.0051220907, 30.033363, 0.0031928068],
         [4.9894953, -0.0010001895, 9.988863, -0.003141924, 14.981462, -0.0053801131,
          19.996716, -0.0038139231, 24.99671, -0.009917195, 30.018299, 0.0032096501],
         [4.9774899, -0.00039219172, 9.9804173, -0.0038252959, 14.972247, -0.0037231755,
          19.980202, -0.013692964, 25.013212, -0.020535234, 29.995989, 0.012931594],
         [5.0008202, -0.0027234461, 9.8039484, 0.025389384, 14.318665, -0.016633976,
          18.748871, 0.10902442, 22.819221, 0.11468287, 26.226105, 0.21581909]],
    ],
}
# fmt: on
# Tolerance: the pins carry 8 significant digits of the float32 actions (rounding <= 5e-8
# relative), and float64 inference gives the same float32 actions whatever the batch (the
# seeds run one at a time give these same numbers), so rtol 1e-6 leaves room for rounding
# only. Even float32 inference moves them by up to 3e-5 relative for blockpush and 1e-5 for
# kitchen (for pusht 2e-7, inside the tolerance).
PIN_RTOL, PIN_ATOL = 1e-6, 1e-9


def closed_loop_actions(name: str, steps: int = 4) -> np.ndarray:
    """zoo:NAME's actions (seed, step, action) in closed loop from env.reset(seed) for each
    of PIN_SEEDS, the environments stepped side by side."""
    import vqbet_cli
    from vqbet_cli.envs import make_env

    policy = vqbet_cli.load_policy(f"zoo:{name}", dtype="float64")
    card = json.loads((shipped(name) / "card.json").read_text())
    assert policy.sampling.temperature == card["sampling"]["temperature"]
    assert policy.sampling.seed == 0
    from vqbet_cli.observations import stack

    envs = [make_env(policy.env) for _ in PIN_SEEDS]
    obs = stack([env.reset(seed=seed)[0] for env, seed in zip(envs, PIN_SEEDS, strict=True)])
    policy.reset(len(PIN_SEEDS), keys=PIN_SEEDS)
    actions = []
    for _ in range(steps):
        actions.append(policy.act_batch(obs))
        obs = stack([env.step(a)[0] for env, a in zip(envs, actions[-1], strict=True)])
    return np.stack(actions, axis=1)


@pytest.mark.parametrize(
    "name", ["pusht", "blockpush", "kitchen", "pusht-image", "ur3blockpush", "driving"]
)
def test_zoo_model_actions_are_pinned(name: str) -> None:
    # The first step's actions depend on the reset observations alone; later ones also on
    # the environment's response to the actions before.
    actions = closed_loop_actions(name)
    np.testing.assert_allclose(actions, PINNED_ACTIONS[name], rtol=PIN_RTOL, atol=PIN_ATOL)


def widened_band(interval: dict, episodes: int, top: float, z: float = 3.0) -> tuple[float, float]:
    """Where the mean of `episodes` episodes on other seeds is expected: the card's 95%
    interval (1.96 standard errors of a mean over interval["n"] episodes each side) widened
    to `z` standard errors of a mean over `episodes`, within the metric's range [0, top]."""
    mean = interval["mean"]
    widen = z / 1.96 * (interval["n"] / episodes) ** 0.5
    low = mean - (mean - interval["ci95_low"]) * widen
    high = mean + (interval["ci95_high"] - mean) * widen
    return max(0.0, low), min(top, high)


# A short evaluation on the first of the card's seeds must score inside the card's interval
# widened for its fewer episodes (`widened_band`, 3 standard errors; the upper ends are the
# metrics' maxima, so a change that only reshuffles the rollouts, a new sampling stream say,
# falls out about 1 time in 700, and a policy that no longer works does not reach the band).
# Each band against the card's largest evaluation; measured by this test on the shipped
# models (2026-12-21):
# - pusht, final coverage over 20 episodes, from the 500-episode 0.821 (0.793 .. 0.849):
#   band 0.610 .. 1; measured 0.944. The 25 runs of 20 in the card's 500 episodes: 0.693 .. 0.951.
# - blockpush, p2 over 20 episodes, from 0.76 (0.67 .. 0.83) over 100: band 0.444 .. 1;
#   measured 0.80. The 5 runs of 20 in the card's 100 episodes: 0.60 .. 0.80.
# - kitchen, tasks done of 4 over 10 episodes, from 3.13 (2.92 .. 3.34) over 100: band
#   2.115 .. 4; measured 2.6. The 10 runs of 10 in the card's 100 episodes: 2.6 .. 3.8.
# - pusht-image, final coverage over 20 episodes, from the 500-episode 0.682 (0.651 ..
#   0.713): band 0.447 .. 0.917 (slow: 35 s on the 2-core AMD EPYC).
# - ur3blockpush, blocks placed of 2 over 20 episodes, from 1.88 (1.81 .. 1.95) over 100:
#   band 1.64 .. 2; measured 1.80 (2026-12-22).
# - driving, mission success over 20 episodes, from 0.94 (0.875 .. 0.972) over 100: band
#   0.718 .. 1 (2026-12-25).
CLOSED_LOOP = {
    "pusht": ("final_coverage", 20, 1.0),
    "pusht-image": ("final_coverage", 20, 1.0),
    "blockpush": ("p2", 20, 1.0),
    "kitchen": ("tasks_mean", 10, 4.0),
    "ur3blockpush": ("blocks_mean", 20, 2.0),
    "driving": ("success_rate", 20, 1.0),
}


@pytest.mark.parametrize(
    "name",
    [
        "pusht",
        "blockpush",
        "ur3blockpush",
        pytest.param("driving", marks=pytest.mark.slow),  # 20 s
        pytest.param("pusht-image", marks=pytest.mark.slow),
        pytest.param("kitchen", marks=pytest.mark.slow),
    ],
)
def test_zoo_model_closed_loop_stays_in_its_band(
    name: str, cli, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    metric, episodes, top = CLOSED_LOOP[name]
    card = json.loads((shipped(name) / "card.json").read_text())
    reference = max(card["evaluations"], key=lambda e: e["episodes"])
    low, high = widened_band(reference[metric], episodes, top)
    monkeypatch.chdir(tmp_path)  # the evaluation is written to ./eval/zoo-NAME/
    # One torch thread: the same figures, and on a 2-core machine shared with other work
    # several times faster than two threads contending with it.
    seeds = ["--episodes", episodes, "--seed", reference["seed0"]]
    threads = torch.get_num_threads()
    try:
        result = cli(
            "eval", "--policy", f"zoo:{name}", *seeds, "--dtype", "float64", "--no-plots",
            "--json", "--threads", 1,
        )  # fmt: skip
    finally:
        torch.set_num_threads(threads)
    assert result.code == 0, result.stderr
    value = json.loads(result.stdout)[metric]["mean"]
    assert low <= value <= high, f"zoo:{name} {metric} {value:.3f} outside {low:.3f} .. {high:.3f}"


def test_zoo_driving_plans_turn_the_way_the_mission_token_says() -> None:
    """A fixed scene 6.6 m before the junction (seed 5, driven there by the expert): the
    plan goes straight on for "straight" and turns to opposite sides for "left" and
    "right" (on highway-env's map +y is the driver's right, so "left" plans end at -y)."""
    pytest.importorskip("highway_env")
    import vqbet_cli
    from vqbet_cli.envs.driving import tokens
    from vqbet_cli.envs.driving.env import DrivingEnv
    from vqbet_cli.envs.driving.plans import plan_side

    policy = vqbet_cli.load_policy("zoo:driving", dtype="float64")
    env = DrivingEnv()
    obs, _ = env.reset(seed=5, options={"mission": "straight"})
    while (ahead := env._distance_to_stop_line()) is not None and ahead > 10:
        obs, *_ = env.step(env.expert_plan())
    sides = {}
    for mission in tokens.MISSIONS:
        policy.reset(1, keys=[0])
        plan = policy.act(tokens.with_mission(obs, tokens.mission_index(mission)))
        sides[mission] = int(plan_side(plan[None])[0])
    assert sides == {"left": -1, "straight": 0, "right": 1}
