from __future__ import annotations

import math

import numpy as np
import pytest

from vqbet_cli.envs.blockpush.env import (
    ACTION_DIM,
    BLOCK_SIZE,
    GOAL_DISTANCE,
    MAX_STEPS,
    N_MODES,
    OBS_DIM,
    OBS_FIELDS,
    PUSHER_RADIUS,
    PUSHER_START,
    WORKSPACE,
    BlockPushEnv,
    mode_name,
    wrap_yaw,
)
from vqbet_cli.envs.blockpush.expert import BlockPushOracle, MistakenOracle, make_expert

CONTACT = BLOCK_SIZE / 2 + PUSHER_RADIUS  # pusher centre to block centre, touching a face


def scene(
    blocks: tuple[tuple[float, float, float], tuple[float, float, float]],
    targets: tuple[tuple[float, float], tuple[float, float]],
    pusher: tuple[float, float],
) -> np.ndarray:
    """A get_state vector: blocks (x, y, yaw), targets (x, y) at yaw 0, pusher at rest."""
    return np.array(
        [*blocks[0], *blocks[1], *targets[0], 0.0, *targets[1], 0.0, *pusher, *pusher],
        dtype=np.float64,
    )


def run_oracle(env: BlockPushEnv, oracle: BlockPushOracle, seed: int) -> list[dict]:
    obs, info = env.reset(seed=seed)
    oracle.reset(obs)
    infos = [info]
    while True:
        obs, _, terminated, truncated, info = env.step(oracle.act(obs))
        infos.append(info)
        if terminated or truncated:
            return infos


def test_constants_and_spaces():
    env = BlockPushEnv()
    assert OBS_DIM == 16 and len(OBS_FIELDS) == OBS_DIM and len(set(OBS_FIELDS)) == OBS_DIM
    assert env.observation_space.shape == (OBS_DIM,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.shape == (ACTION_DIM,) == (2,)
    assert env.max_steps == MAX_STEPS == 350


def test_reset_is_deterministic_per_seed():
    env = BlockPushEnv()
    first, _ = env.reset(seed=7)
    state = env.get_state()
    env.step([0.03, 0.05])
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(state, env.get_state())
    other, _ = BlockPushEnv().reset(seed=8)
    assert not np.allclose(first[:12], other[:12])


def test_start_distribution():
    env = BlockPushEnv()
    for seed in range(60):
        env.reset(seed=seed)
        s = env.get_state()
        blocks, targets = s[[0, 1, 3, 4]].reshape(2, 2), s[[6, 7, 9, 10]].reshape(2, 2)
        assert np.all((blocks[:, 0] >= 0.3) & (blocks[:, 0] <= 0.5))
        assert np.all((blocks[:, 1] >= -0.35) & (blocks[:, 1] <= -0.05))
        assert np.all((targets[:, 0] >= 0.3) & (targets[:, 0] <= 0.5))
        assert np.all((targets[:, 1] >= 0.05) & (targets[:, 1] <= 0.35))
        assert np.hypot(*(blocks[0] - blocks[1])) >= 0.1
        assert np.hypot(*(targets[0] - targets[1])) >= 0.12
        assert np.all(np.abs(s[[2, 5, 8, 11]]) <= math.pi / 4)
        np.testing.assert_array_equal(s[12:16], [*PUSHER_START, *PUSHER_START])


def test_observation_matches_state_in_field_order():
    env = BlockPushEnv()
    obs, info = env.reset(seed=3)
    for action in ([0.0, 0.05], [0.02, 0.05], [0.0, 0.05], [-0.03, 0.04]):
        assert obs.shape == (OBS_DIM,) and obs.dtype == np.float32
        state = env.get_state()
        expected = state.copy()
        for i in (2, 5, 8, 11):
            expected[i] = wrap_yaw(state[i])
        np.testing.assert_allclose(obs, expected.astype(np.float32), atol=1e-6)
        named = dict(zip(OBS_FIELDS, obs, strict=True))
        x0, y0, yaw0 = env.sim.block_pose(0)
        assert named["block0_x"] == pytest.approx(x0, abs=1e-6)
        assert named["block0_y"] == pytest.approx(y0, abs=1e-6)
        assert named["block0_yaw"] == pytest.approx(wrap_yaw(yaw0), abs=1e-6)
        assert named["block1_x"] == pytest.approx(env.sim.block_pose(1)[0], abs=1e-6)
        assert named["target1_y"] == pytest.approx(env.targets[1, 1], abs=1e-6)
        assert named["pusher_x"] == pytest.approx(env.sim.pusher_pos[0], abs=1e-6)
        assert named["pusher_target_y"] == pytest.approx(env.sim.target[1], abs=1e-6)
        assert set(info) >= {"placements", "n_placed", "mode", "is_success"}
        obs, _, _, _, info = env.step(action)
    # The pusher target is the sum of the actions; the pusher follows it closely.
    assert obs[14] == pytest.approx(0.4 - 0.01, abs=1e-6)
    assert obs[15] == pytest.approx(-0.45 + 0.19, abs=1e-6)
    assert np.hypot(*(obs[12:14] - obs[14:16])) < 0.005


def test_wrap_yaw_range():
    for yaw in np.linspace(-7, 7, 57):
        w = wrap_yaw(float(yaw))
        assert -math.pi / 4 < w <= math.pi / 4 + 1e-12
        # Same square: differs by a whole number of quarter turns.
        quarters = (yaw - w) / (math.pi / 2)
        assert quarters == pytest.approx(round(quarters), abs=1e-9)
    assert wrap_yaw(math.pi / 4) == pytest.approx(math.pi / 4)
    assert wrap_yaw(-math.pi / 4) == pytest.approx(math.pi / 4)


def test_state_round_trip():
    env = BlockPushEnv()
    env.reset(seed=11)
    for _ in range(5):
        obs, *_ = env.step([0.0, 0.04])
    state = env.get_state()
    again, info = BlockPushEnv().reset(options={"state": state})
    np.testing.assert_allclose(again, obs, atol=1e-6)
    assert info["placements"] == []
    with pytest.raises(ValueError):
        env.reset(options={"state": state[:10]})


def test_actions_are_clipped_and_target_bounded():
    env = BlockPushEnv()
    env.reset(seed=0)
    obs, *_ = env.step([0.5, 0.0])
    assert obs[14] == pytest.approx(PUSHER_START[0] + 0.1)
    for _ in range(10):
        obs, *_ = env.step([0.1, -0.1])
    assert obs[14] == pytest.approx(WORKSPACE[0][1])
    assert obs[15] == pytest.approx(WORKSPACE[1][0])
    assert np.hypot(*(obs[12:14] - obs[14:16])) < 0.01


@pytest.mark.parametrize(
    "action", [[0.1, 0.2, 0.3], [0.1], [[0.1, 0.2]], [np.nan, 0.0], [0.0, np.inf], []]
)
def test_bad_actions_raise(action):
    env = BlockPushEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.asarray(action, dtype=np.float64))


def test_blocks_stop_when_not_pushed():
    env = BlockPushEnv()
    env.reset(
        options={
            "state": scene(
                ((0.4, -0.2, 0.0), (0.2, -0.2, 0.0)), ((0.3, 0.3), (0.5, 0.3)), (0.4, -0.26)
            )
        }
    )
    for _ in range(3):
        obs, *_ = env.step([0.0, 0.1])
    assert obs[1] > -0.1  # pushed
    assert env.sim.block_speeds()[0, 0] > 0.2  # and moving at the end of the push
    env.step([0.0, -0.1])  # the pusher leaves
    positions = []
    for _ in range(10):
        obs, *_ = env.step([0.0, 0.0])
        positions.append(obs[:2].copy())
    assert np.all(env.sim.block_speeds() < 1e-6)
    np.testing.assert_array_equal(positions[-1], positions[2])


def test_free_sliding_block_decelerates():
    env = BlockPushEnv()
    env.reset(seed=0)
    body = env.sim.blocks[0]
    start = np.array(env.get_state()[:2])
    body.velocity = (300.0, 0.0)  # 0.3 m/s, in the simulation's mm/s
    body.angular_velocity = 5.0
    env.step([0.0, 0.0])
    after_one = env.sim.block_speeds()[0]
    for _ in range(9):
        env.step([0.0, 0.0])
    assert after_one[0] < 0.3 and after_one[1] < 5.0
    assert np.all(env.sim.block_speeds()[0] == 0.0)
    travelled = np.hypot(*(env.get_state()[:2] - start))
    assert 0.001 < travelled < 0.03


def test_placements_first_pair_and_distinct_targets():
    # Both blocks are inside target 0 at reset; only block 0 can take it, target 1 is empty.
    env = BlockPushEnv()
    _, info = env.reset(
        options={
            "state": scene(
                ((0.3, 0.2, 0.0), (0.3, 0.245, 0.0)), ((0.3, 0.222), (0.5, 0.2)), (0.5, -0.1)
            )
        }
    )
    assert info["placements"] == [[0, 0]]
    assert info["n_placed"] == 1 and info["mode"] == 0 and not info["is_success"]
    assert info["blocks_in_target_now"] == 1


def steer(env: BlockPushEnv, point: tuple[float, float], steps: int) -> tuple:
    """Move the pusher target towards `point` in `steps` equal moves; the last step's result."""
    for k in range(steps):
        here = env.sim.target
        result = env.step((np.asarray(point) - here) / (steps - k))
        if result[2]:
            break
    return result


def test_placements_are_sticky_and_ordered():
    # Block 0 starts in target 1 and is pushed out of it, through target 0 (block 0 is used,
    # so that places nothing); then block 1 is pushed into target 0 and the episode ends.
    env = BlockPushEnv()
    _, info = env.reset(
        options={
            "state": scene(
                ((0.4, 0.1, 0.0), (0.55, 0.25, 0.0)),
                ((0.4, 0.25), (0.4, 0.1)),
                (0.4, 0.1 - CONTACT - 0.004),
            )
        }
    )
    assert info["placements"] == [[0, 1]] and info["mode"] == 1 and info["n_placed"] == 1
    now = []
    for _ in range(9):
        obs, reward, terminated, _, info = env.step([0.0, 0.03])
        now.append((info["blocks_in_target_now"], math.hypot(obs[0] - 0.4, obs[1] - 0.25)))
        assert info["placements"] == [[0, 1]] and reward == 0.5 and not terminated
    assert now[2][0] == 0  # block 0 left target 1 ...
    assert any(n == 1 and d < GOAL_DISTANCE for n, d in now)  # ... crossed target 0 ...
    assert obs[1] > 0.25 + GOAL_DISTANCE and info["blocks_in_target_now"] == 0  # ... and left
    # Around block 1 (above it, then to its right), then push it along -x into target 0.
    steer(env, (0.62, 0.32), 6)
    steer(env, (0.62, 0.25), 3)
    assert env.get_state()[3] == pytest.approx(0.55, abs=1e-6)  # not touched on the way
    obs, reward, terminated, _, info = steer(env, (0.42, 0.25), 8)
    assert terminated and info["is_success"] and reward == 1.0
    assert info["placements"] == [[0, 1], [1, 0]] and info["mode"] == 1


def test_placements_in_oracle_episode_only_grow():
    env = BlockPushEnv()
    infos = run_oracle(env, BlockPushOracle(2, np.random.default_rng(0)), seed=5)
    for before, after in zip(infos, infos[1:], strict=False):
        assert after["placements"][: len(before["placements"])] == before["placements"]
        assert after["n_placed"] == len(after["placements"])
    assert [i["n_placed"] for i in infos].count(1) > 0  # passed through one placement
    assert infos[-1]["placements"] == [[1, 0], [0, 1]]


@pytest.mark.parametrize("mode", range(N_MODES))
def test_oracle_succeeds_in_its_mode(mode):
    env = BlockPushEnv()
    block, target = divmod(mode, 2)
    for seed in (0, 1, 2):
        oracle = BlockPushOracle(mode, np.random.default_rng(seed))
        infos = run_oracle(env, oracle, seed)
        final = infos[-1]
        assert final["is_success"], (mode, seed)
        assert final["mode"] == oracle.mode == mode
        assert final["placements"] == [[block, target], [1 - block, 1 - target]]
        assert len(infos) - 1 < MAX_STEPS


def test_oracle_with_noise_still_succeeds():
    env = BlockPushEnv()
    for seed in (0, 1):
        oracle = make_expert(env, np.random.default_rng(seed), noise=0.01)
        infos = run_oracle(env, oracle, seed)
        assert infos[-1]["is_success"] and infos[-1]["mode"] == oracle.mode


def test_oracle_actions_and_determinism():
    env = BlockPushEnv()
    runs = []
    for _ in range(2):
        oracle = BlockPushOracle(1, np.random.default_rng(4), noise=0.005)
        obs, _ = env.reset(seed=4)
        oracle.reset(obs)
        actions = []
        for _ in range(20):
            action = oracle.act(obs)
            assert action.shape == (2,) and action.dtype == np.float32
            actions.append(action)
            obs, *_ = env.step(action)
        runs.append(np.stack(actions))
    np.testing.assert_array_equal(runs[0], runs[1])
    with pytest.raises(ValueError):
        BlockPushOracle(4, np.random.default_rng(0))


def test_make_expert_spreads_modes():
    env = BlockPushEnv()
    modes = [make_expert(env, np.random.default_rng(s)).mode for s in range(400)]
    counts = np.bincount(modes, minlength=N_MODES)
    assert counts.sum() == 400 and np.all((counts > 70) & (counts < 130))


def test_mode_name():
    assert mode_name(0) == "b0->t0, b1->t1"
    assert mode_name(1) == "b0->t1, b1->t0"
    assert mode_name(2) == "b1->t0, b0->t1"
    assert mode_name(3) == "b1->t1, b0->t0"
    assert mode_name(-1) == "none"
    with pytest.raises(ValueError):
        mode_name(4)


def test_truncation_at_max_steps():
    env = BlockPushEnv(max_steps=5)
    env.reset(seed=0)
    for step in range(1, 6):
        _, reward, terminated, truncated, info = env.step([0.0, 0.0])
        assert not terminated and reward == 0.0
        assert truncated == (step == 5)
    obs, _ = BlockPushEnv().reset(seed=0)
    env = BlockPushEnv()
    env.reset(seed=0)
    truncations = [env.step([0.0, 0.0])[3] for _ in range(MAX_STEPS)]
    assert truncations.index(True) == MAX_STEPS - 1


def test_render():
    env = BlockPushEnv(render_mode="rgb_array", render_size=96)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (96, 96, 3) and first.dtype == np.uint8
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 4  # background and 5 shapes
    for _ in range(3):
        env.step([0.1, 0.0])
    moved = env.render()
    assert not np.array_equal(first, moved)
    # The pusher started at (0.4, -0.45): column (0.4 + 0.1) * 96, row (0.5 + 0.45) * 96.
    row, col = int(0.95 * 96), int(0.5 * 96)
    assert first[row, col].max() < 120 and moved[row, col].min() == 255
    assert BlockPushEnv(render_mode="rgb_array", render_size=64).render().shape == (64, 64, 3)
    assert BlockPushEnv().render() is None
    with pytest.raises(ValueError):
        BlockPushEnv(render_mode="human")


def _run_mistaken(seed: int, mode: int) -> tuple[MistakenOracle, list[dict], float]:
    """A MistakenOracle that errs in both pairs; also how far its executed actions strayed
    from the correct oracle's (the largest difference)."""
    env = BlockPushEnv()
    oracle = MistakenOracle(mode, np.random.default_rng(seed), noise=0.0, mistakes=1.0)
    obs, info = env.reset(seed=seed)
    oracle.reset(obs)
    infos, stray = [info], 0.0
    while True:
        action = oracle.act(obs)
        # Without noise, what is recorded is exactly the correct oracle's action.
        np.testing.assert_array_equal(oracle.label_action, oracle.clean_action)
        stray = max(stray, float(np.abs(action - oracle.label_action).max()))
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return oracle, infos, stray


@pytest.mark.parametrize("mode", range(N_MODES))
def test_mistaken_oracle_errs_then_recovers_in_its_mode(mode: int) -> None:
    oracle, infos, stray = _run_mistaken(seed=11 + mode, mode=mode)
    assert oracle.mistaken_stages, "both wrong spots were refused: pick another seed"
    assert oracle.handed_over and stray > 0.005  # a wrong push was executed
    block, target = divmod(mode, 2)
    assert infos[-1]["is_success"]
    assert infos[-1]["placements"] == [[block, target], [1 - block, 1 - target]]


def test_mistakes_are_refused_outside_zero_to_one() -> None:
    with pytest.raises(ValueError, match="mistakes"):
        MistakenOracle(0, np.random.default_rng(0), mistakes=1.5)


def test_make_expert_without_mistakes_is_the_plain_oracle() -> None:
    env = BlockPushEnv()
    assert type(make_expert(env, np.random.default_rng(0))) is BlockPushOracle
    mistaken = make_expert(env, np.random.default_rng(0), mistakes=0.5)
    assert isinstance(mistaken, MistakenOracle)
    assert mistaken.mode == make_expert(env, np.random.default_rng(0)).mode


def test_oracle_without_phase_memory_still_succeeds(monkeypatch: pytest.MonkeyPatch) -> None:
    import vqbet_cli.envs.blockpush.expert as oracle_module

    monkeypatch.setattr(oracle_module, "PHASE_HYSTERESIS", False)
    monkeypatch.setattr(oracle_module, "REPLAN_DEVIATION", 0.0)
    env = BlockPushEnv()
    for mode in range(N_MODES):
        oracle = BlockPushOracle(mode, np.random.default_rng(mode))
        final = run_oracle(env, oracle, seed=20 + mode)[-1]
        assert final["is_success"] and final["mode"] == mode


@pytest.mark.parametrize("first_mode", [0, 3])
def test_oracle_takes_over_after_one_pair_in_the_placed_mode(first_mode: int) -> None:
    env = BlockPushEnv()
    obs, info = env.reset(seed=4)
    first = BlockPushOracle(first_mode, np.random.default_rng(0))
    first.reset(obs)
    while info["n_placed"] == 0:
        obs, _, _, _, info = env.step(first.act(obs))
    # Whatever mode the second oracle was made with, the placed pair decides it.
    second = BlockPushOracle(3 - first_mode, np.random.default_rng(1))
    second.take_over(obs, info)
    assert second.mode == first_mode and second.stage == 1
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(second.act(obs))
        done = terminated or truncated
    assert info["is_success"] and info["mode"] == first_mode


def test_oracle_takes_over_a_scene_nothing_was_placed_in() -> None:
    env = BlockPushEnv()
    obs, info = env.reset(seed=6)
    for _ in range(15):  # wander off sideways first
        obs, _, _, _, info = env.step(np.array([0.03, 0.0], np.float32))
    oracle = BlockPushOracle(1, np.random.default_rng(0))
    oracle.take_over(obs, info)
    assert oracle.mode == 1 and oracle.stage == 0
    infos = run_oracle_from(env, oracle, obs)
    assert infos[-1]["is_success"] and infos[-1]["mode"] == 1


def run_oracle_from(env: BlockPushEnv, oracle: BlockPushOracle, obs: np.ndarray) -> list[dict]:
    infos = []
    while True:
        obs, _, terminated, truncated, info = env.step(oracle.act(obs))
        infos.append(info)
        if terminated or truncated:
            return infos
