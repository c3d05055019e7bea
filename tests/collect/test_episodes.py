"""Generic expert collection, on a toy environment registered for the test."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from vqbet_cli.collect.episodes import CollectInterrupted, collect_episodes
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.envs import registry
from vqbet_cli.errors import NotAvailableError, OutputExistsError, UsageError


class LineEnv(gym.Env):
    """A point on a line that must reach one of two ends; the end reached is the mode."""

    metadata = {"render_fps": 10}

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        super().reset(seed=seed)
        self.x = float(np.random.default_rng(seed).uniform(-0.5, 0.5))
        return np.array([self.x], np.float32), {"mode": -1}

    def step(self, action):  # noqa: ANN001, ANN201
        self.x += float(np.asarray(action).reshape(-1)[0])
        done = abs(self.x) >= 1.0
        info = {"is_success": done, "mode": int(self.x > 0) if done else -1}
        return np.array([self.x], np.float32), 0.0, done, False, info


class LineExpert:
    def __init__(self, rng: np.random.Generator, noise: float) -> None:
        self.mode = int(rng.integers(2))
        self.noise, self.rng = noise, rng
        self.calls = 0

    def reset(self, obs: np.ndarray) -> None:
        self.calls = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        step = 0.25 if self.mode == 1 else -0.25
        return np.array([step + self.rng.normal(0, self.noise) if self.noise else step])


def make_line_expert(env: LineEnv, rng: np.random.Generator, noise: float = 0.0) -> LineExpert:
    return LineExpert(rng, noise)


@pytest.fixture(autouse=True)
def line_env(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = registry.EnvSpec(
        name="line",
        env_class=lambda: LineEnv,
        gym_id="test/Line-v0",
        description="toy",
        expert=make_line_expert,
    )
    monkeypatch.setitem(registry.ENVS, "line", spec)


def test_collect_writes_a_valid_store_with_modes(tmp_path: Path) -> None:
    out = tmp_path / "line.zarr"
    summary = collect_episodes("line", out, 12, seed=3)
    assert summary.episodes == 12 and not summary.interrupted
    assert validate_store(out) == []
    store = EpisodeStore.open(out)
    assert store.env == "line" and store.fps == 10
    assert list(store.meta("seed")) == list(range(3, 15))
    # The expert's chosen mode is the one the environment saw completed.
    assert (store.meta("mode") == store.meta("env_mode")).all()
    assert set(store.meta("mode")) == {0, 1}
    assert summary.success_rate == 1.0
    assert sum(summary.mode_counts.values()) == 12


def test_collect_is_the_same_with_workers(tmp_path: Path) -> None:
    one = collect_episodes("line", tmp_path / "a.zarr", 8, noise=0.05)
    two = collect_episodes("line", tmp_path / "b.zarr", 8, noise=0.05, workers=2)
    a, b = EpisodeStore.open(one.path), EpisodeStore.open(two.path)
    assert np.array_equal(a.read("action"), b.read("action"))
    assert np.array_equal(a.episode_ends, b.episode_ends)


def test_collect_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "line.zarr"
    collect_episodes("line", out, 2)
    before = EpisodeStore.open(out).read("action")
    with pytest.raises(OutputExistsError):
        collect_episodes("line", out, 3, seed=50)
    assert np.array_equal(EpisodeStore.open(out).read("action"), before)
    assert collect_episodes("line", out, 3, seed=50, force=True).episodes == 3


def test_collect_refuses_a_negative_seed_before_writing(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--seed must be >= 0"):
        collect_episodes("line", tmp_path / "neg.zarr", 2, seed=-1)
    assert not list(tmp_path.iterdir())


def test_interrupted_collect_keeps_finished_episodes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vqbet_cli.collect.episodes as collect

    real = collect.run_expert_episode

    def interrupt_at_five(env_name: str, seed: int, *args: object):  # noqa: ANN202
        if seed == 5:
            raise KeyboardInterrupt
        return real(env_name, seed, *args)

    monkeypatch.setattr(collect, "run_expert_episode", interrupt_at_five)
    out = tmp_path / "line.zarr"
    with pytest.raises(CollectInterrupted) as caught:
        collect_episodes("line", out, 20)
    assert caught.value.summary.episodes == 5
    assert validate_store(out) == []
    assert list(EpisodeStore.open(out).meta("seed")) == [0, 1, 2, 3, 4]
    assert not list(tmp_path.glob(".*partial"))


def test_env_without_expert_is_refused(tmp_path: Path) -> None:
    with pytest.raises(NotAvailableError):
        collect_episodes("pusht", tmp_path / "x.zarr", 1)
    assert not (tmp_path / "x.zarr").exists()


def test_record_clean_stores_the_noise_free_actions(tmp_path: Path) -> None:
    noisy = collect_episodes("blockpush", tmp_path / "noisy.zarr", 2, seed=5, noise=0.01)
    clean = collect_episodes(
        "blockpush", tmp_path / "clean.zarr", 2, seed=5, noise=0.01, record_clean=True
    )
    assert noisy.steps == clean.steps
    a, b = EpisodeStore.open(noisy.path), EpisodeStore.open(clean.path)
    # The same noisy actions were executed, so the scenes match step for step...
    assert np.array_equal(a.read("obs"), b.read("obs"))
    # ...but the clean store holds what the expert meant, not what the noise made of it.
    diff = a.read("action") - b.read("action")
    assert 0.005 < float(np.std(diff)) < 0.02
    assert b.attrs["record_clean"] is True and a.attrs["record_clean"] is False


def test_record_clean_without_noise_changes_nothing(tmp_path: Path) -> None:
    plain = collect_episodes("blockpush", tmp_path / "a.zarr", 1, seed=9)
    clean = collect_episodes("blockpush", tmp_path / "b.zarr", 1, seed=9, record_clean=True)
    a, b = EpisodeStore.open(plain.path), EpisodeStore.open(clean.path)
    assert np.array_equal(a.read("action"), b.read("action"))


def _executed(store: EpisodeStore) -> tuple[np.ndarray, np.ndarray]:
    """(stored, executed) actions of episode 0, the executed ones read off the moves of the
    pusher's target in the observations (obs 14-15)."""
    ep = store.episode(0)
    moves = np.diff(ep["obs"][:, 14:16].astype(np.float64), axis=0)
    return ep["action"][:-1].astype(np.float64), moves


def test_mistakes_store_the_correct_oracle_not_the_executed_push(tmp_path: Path) -> None:
    plain = collect_episodes("blockpush", tmp_path / "a.zarr", 2, seed=3)
    erring = collect_episodes("blockpush", tmp_path / "b.zarr", 2, seed=3, mistakes=1.0)
    a, b = EpisodeStore.open(plain.path), EpisodeStore.open(erring.path)
    assert b.attrs["mistakes"] == 1.0 and a.attrs["mistakes"] == 0.0
    assert erring.success_rate == 1.0 and validate_store(erring.path) == []
    stored, executed = _executed(a)
    assert np.abs(stored - executed).max() < 1e-5  # plain: what was done is what is stored
    stored, executed = _executed(b)
    # A wrong push was executed, and its actions are not what the store holds.
    assert np.abs(stored - executed).max() > 0.005


def test_mistakes_need_an_expert_that_can_make_them(tmp_path: Path) -> None:
    with pytest.raises(NotAvailableError, match="mistakes"):
        collect_episodes("line", tmp_path / "x.zarr", 1, mistakes=0.5)
    with pytest.raises(UsageError, match="mistakes"):
        collect_episodes("blockpush", tmp_path / "x.zarr", 1, mistakes=2.0)
    assert not (tmp_path / "x.zarr").exists()


@pytest.mark.slow  # about 10 s
def test_takeover_stores_only_the_experts_part(tmp_path: Path) -> None:
    from vqbet_cli.collect.takeover import Takeover
    from vqbet_cli.envs.blockpush.env import BlockPushEnv

    takeover = Takeover(("zoo:blockpush",), share=1.0, max_steps=30)
    summary = collect_episodes("blockpush", tmp_path / "t.zarr", 3, seed=11, takeover=takeover)
    store = EpisodeStore.open(summary.path)
    assert validate_store(summary.path) == []
    assert store.attrs["takeover_policies"] == ["zoo:blockpush"]
    assert summary.taken_over == 3
    for i in range(3):
        lead_in = int(store.meta("lead_in")[i])
        assert takeover.lead_in(11 + i) == ("zoo:blockpush", lead_in) and 1 <= lead_in <= 30
        start, _ = BlockPushEnv().reset(seed=11 + i)
        first = store.episode(i)["obs"][0]
        # The stored episode begins where the policy left the pusher, not at the start.
        assert np.abs(first[12:16] - start[12:16]).max() > 0.005
        # The stored actions are the executed ones (the pusher target's moves).
        ep = store.episode(i)
        moves = np.diff(ep["obs"][:, 14:16].astype(np.float64), axis=0)
        assert np.abs(ep["action"][:-1] - moves).max() < 1e-5
        if store.meta("success")[i]:
            assert store.meta("mode")[i] == store.meta("env_mode")[i]
    again = collect_episodes(
        "blockpush", tmp_path / "u.zarr", 3, seed=11, takeover=takeover, workers=2
    )
    other = EpisodeStore.open(again.path)
    for i in range(3):
        assert np.array_equal(store.episode(i)["action"], other.episode(i)["action"])


def test_takeover_share_draws_lead_ins_per_seed() -> None:
    from vqbet_cli.collect.takeover import Takeover

    takeover = Takeover(("a", "b"), share=0.5, max_steps=50)
    lead_ins = [takeover.lead_in(s) for s in range(400)]
    begun = [(p, n) for p, n in lead_ins if p]
    assert 0.4 < len(begun) / 400 < 0.6
    assert all(n == 0 for p, n in lead_ins if p is None)
    assert min(n for _, n in begun) >= 1 and max(n for _, n in begun) <= 50
    assert 0.35 < sum(p == "a" for p, _ in begun) / len(begun) < 0.65  # both policies used
    assert lead_ins == [takeover.lead_in(s) for s in range(400)]


def test_takeover_refusals(tmp_path: Path) -> None:
    from vqbet_cli.collect.takeover import Takeover
    from vqbet_cli.errors import UnknownNameError

    out = tmp_path / "x.zarr"
    with pytest.raises(UsageError, match="at least one"):
        collect_episodes("blockpush", out, 1, takeover=Takeover(()))
    with pytest.raises(UsageError, match="share"):
        collect_episodes("blockpush", out, 1, takeover=Takeover(("zoo:blockpush",), share=0.0))
    with pytest.raises(UsageError, match="max-steps"):
        collect_episodes("blockpush", out, 1, takeover=Takeover(("zoo:blockpush",), max_steps=0))
    with pytest.raises(NotAvailableError, match="take over"):
        collect_episodes("line", out, 1, takeover=Takeover(("zoo:blockpush",)))
    with pytest.raises(UsageError, match="not blockpush"):
        collect_episodes("blockpush", out, 1, takeover=Takeover(("zoo:blockpush", "zoo:pusht")))
    with pytest.raises(UnknownNameError):
        collect_episodes("blockpush", out, 1, takeover=Takeover(("zoo:nothing",)))
    assert not out.exists()


def test_an_episode_the_policy_finishes_is_the_seeds_plain_episode(tmp_path: Path) -> None:
    from vqbet_cli.collect.takeover import Takeover

    # Seed 49 draws a 347-step lead-in, and zoo:blockpush places both blocks well within it:
    # the episode stored is then the oracle's own episode of that seed.
    takeover = Takeover(("zoo:blockpush",), share=1.0, max_steps=350)
    assert takeover.lead_in(49)[1] == 347
    led = collect_episodes("blockpush", tmp_path / "a.zarr", 1, seed=49, takeover=takeover)
    plain = collect_episodes("blockpush", tmp_path / "b.zarr", 1, seed=49)
    a, b = EpisodeStore.open(led.path), EpisodeStore.open(plain.path)
    assert led.taken_over == 0 and int(a.meta("lead_in")[0]) == 0
    assert np.array_equal(a.episode(0)["action"], b.episode(0)["action"])
    assert np.array_equal(a.episode(0)["obs"], b.episode(0)["obs"])


class FlakyLineEnv(LineEnv):
    """LineEnv whose seeds divisible by 3 end at once, failed."""

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        self.doomed = seed is not None and seed % 3 == 0
        return super().reset(seed=seed, options=options)

    def step(self, action):  # noqa: ANN001, ANN201
        obs, reward, done, truncated, info = super().step(action)
        if self.doomed:
            return obs, reward, False, True, {"is_success": False, "mode": -1}
        return obs, reward, done, truncated, info


@pytest.mark.parametrize("workers", [1, 2])
def test_successful_only_keeps_the_completed_episodes_in_seed_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    spec = registry.EnvSpec(
        name="flaky",
        env_class=lambda: FlakyLineEnv,
        gym_id="test/Flaky-v0",
        description="toy",
        expert=make_line_expert,
    )
    monkeypatch.setitem(registry.ENVS, "flaky", spec)
    out = tmp_path / f"flaky{workers}.zarr"
    summary = collect_episodes("flaky", out, 6, seed=0, successful_only=True, workers=workers)
    store = EpisodeStore.open(out)
    assert list(store.meta("seed")) == [1, 2, 4, 5, 7, 8]
    assert store.meta("success").all() and summary.episodes == 6
    assert summary.tried == 9 and summary.success_rate == pytest.approx(6 / 9)
    # Without it, every seed is stored, failures too.
    plain = collect_episodes("flaky", tmp_path / "plain.zarr", 6, seed=0, workers=workers)
    assert plain.tried == 6 and not EpisodeStore.open(plain.path).meta("success").all()


def test_successful_only_gives_up_on_an_expert_that_never_completes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    class Hopeless(FlakyLineEnv):
        def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
            obs, info = super().reset(seed=seed, options=options)
            self.doomed = True
            return obs, info

    spec = registry.EnvSpec(
        name="hopeless",
        env_class=lambda: Hopeless,
        gym_id="test/Hopeless-v0",
        description="toy",
        expert=make_line_expert,
    )
    monkeypatch.setitem(registry.ENVS, "hopeless", spec)
    out = tmp_path / "none.zarr"
    with pytest.raises(UsageError, match="completed 0 of 20 episodes"):
        collect_episodes("hopeless", out, 2, successful_only=True)
    assert not out.exists()
