"""Record an environment's scripted expert into an episode store.

Episode i uses seed `seed + i` for both the environment's reset and the expert's own random
choices (its mode, its noise), so a collection is reproducible and its episodes can be made
in any number of worker processes. The store is written beside the output under a temporary
name and moved into place at the end, or at Ctrl-C with the episodes finished so far.
"""

from __future__ import annotations

import inspect
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import ensure_writable_target, naming, replace_path
from vqbet_cli.collect.takeover import Takeover, check_takeover, run_lead_in
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.registry import get_spec, make_env
from vqbet_cli.errors import NotAvailableError, UsageError

Progress = Callable[[int, int], None]
# `successful_only` gives up after this many tries per wanted episode.
MAX_TRIES_PER_EPISODE = 10


@dataclass
class ExpertEpisode:
    seed: int
    obs: np.ndarray  # (T, O) observation before each action
    actions: np.ndarray  # (T, A)
    mode: int  # the expert's chosen behaviour (-1 when it has none)
    success: bool
    env_mode: int  # the behaviour the environment saw completed (-1: none)
    lead_in: int = 0  # policy steps before the expert took over (`--takeover`), not stored


@dataclass
class CollectSummary:
    path: str
    episodes: int
    steps: int
    success_rate: float
    mode_counts: dict[int, int]
    interrupted: bool
    taken_over: int = 0  # episodes the expert finished after a policy began them
    tried: int = 0  # episodes run (more than `episodes` with `successful_only`)


def expert_factory(env_name: str) -> Callable[..., Any]:
    """The `make_expert(env, rng, noise)` function of an environment, or a clear refusal."""
    spec = get_spec(env_name)
    if spec.expert is None:
        raise NotAvailableError(f"environment '{env_name}' has no scripted expert to collect from")
    return spec.expert


def check_mistakes(env_name: str, mistakes: float) -> None:
    """Refuse a mistake share outside [0, 1], or any for an expert that cannot make them."""
    if not (0.0 <= mistakes <= 1.0):
        raise UsageError("--mistakes must be a share between 0 and 1")
    if mistakes > 0 and "mistakes" not in inspect.signature(expert_factory(env_name)).parameters:
        raise NotAvailableError(f"the expert of '{env_name}' cannot make deliberate mistakes")


def run_expert_episode(
    env_name: str,
    seed: int,
    noise: float,
    record_clean: bool = False,
    mistakes: float = 0.0,
    takeover: Takeover | None = None,
) -> ExpertEpisode:
    """One episode of the environment's expert from `seed`.

    With `record_clean`, the noisy action is executed but the expert's noise-free one
    (its `clean_action`) is stored: the demos then show how to recover from perturbations
    instead of teaching the noise itself. With `mistakes`, that share of the expert's
    sub-tasks goes wrong on purpose and is recovered from; what is stored is what the
    correct expert did (its `label_action`), never the mistake. With `takeover`, the episode
    may begin with that policy (see `vqbet_cli.collect.takeover`); only the expert's part is
    stored."""
    env = make_env(env_name)
    options = {"mistakes": mistakes} if mistakes > 0 else {}

    def start() -> tuple[Any, np.ndarray, dict[str, Any]]:
        expert = expert_factory(env_name)(env, np.random.default_rng(seed), noise, **options)
        obs, info = env.reset(seed=seed)
        expert.reset(obs)
        return expert, obs, info

    expert, obs, info = start()
    lead_policy, lead_in = takeover.lead_in(seed) if takeover else (None, 0)
    if lead_policy:
        obs, info, ended = run_lead_in(env, obs, info, lead_policy, seed, lead_in)
        if ended:  # the policy finished on its own: record the seed's plain episode instead
            lead_in = 0
            expert, obs, info = start()
        else:
            expert.take_over(obs, info)
    observations, actions = [], []
    while True:
        action = np.asarray(expert.act(obs), dtype=np.float32)
        observations.append(np.asarray(obs, dtype=np.float32))
        if record_clean:
            recorded = getattr(expert, "clean_action", action)
        else:
            recorded = getattr(expert, "label_action", action)
        actions.append(np.asarray(recorded, dtype=np.float32))
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return ExpertEpisode(
        seed=seed,
        obs=np.stack(observations),
        actions=np.stack(actions),
        mode=int(getattr(expert, "mode", -1)),
        success=bool(info.get("is_success", False)),
        env_mode=int(info.get("mode", -1)),
        lead_in=lead_in,
    )


def _episode_job(job: tuple[str, int, float, bool, float, Takeover | None]) -> ExpertEpisode:
    return run_expert_episode(*job)


def _ignore_sigint() -> None:
    # Ctrl-C is the parent's to handle; workers just stop when it terminates them.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _episodes(
    env_name: str,
    seeds: Iterable[int],
    noise: float,
    workers: int,
    record_clean: bool,
    mistakes: float = 0.0,
    takeover: Takeover | None = None,
) -> Iterator[ExpertEpisode]:
    jobs = ((env_name, s, noise, record_clean, mistakes, takeover) for s in seeds)
    if workers <= 1:
        yield from map(_episode_job, jobs)
        return
    import multiprocessing as mp

    # Forked workers start instantly; results arrive in seed order. Policies (`takeover`)
    # run torch, whose OpenMP threads do not survive a fork of a process that already used
    # them: such workers are spawned fresh instead.
    context = mp.get_context("spawn" if takeover else "fork")
    with context.Pool(workers, initializer=_ignore_sigint) as pool:
        try:
            yield from pool.imap(_episode_job, jobs, chunksize=4)
        except BaseException:
            pool.terminate()
            raise


def collect_episodes(
    env_name: str,
    out: Path,
    episodes: int,
    *,
    seed: int = 0,
    noise: float = 0.0,
    workers: int = 1,
    force: bool = False,
    progress: Progress | None = None,
    record_clean: bool = False,
    mistakes: float = 0.0,
    takeover: Takeover | None = None,
    successful_only: bool = False,
) -> CollectSummary:
    """Write `episodes` expert episodes to the store `out`; with `successful_only`, only
    those the expert completed are stored (seeds S, S+1, ... run until `episodes` are kept;
    meta/seed says which).

    Ctrl-C keeps the finished episodes: the store is closed, moved into place, and the
    KeyboardInterrupt carries on to the caller.
    """
    if episodes < 1:
        raise UsageError("--episodes must be >= 1")
    if noise < 0 or not np.isfinite(noise):
        raise UsageError("--noise must be a finite number >= 0")
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    if seed < 0:
        raise UsageError("--seed must be >= 0")
    out = Path(out)
    expert_factory(env_name)
    check_mistakes(env_name, mistakes)
    if takeover:
        check_takeover(takeover, env_name)
    ensure_writable_target(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    store = EpisodeStore.create(
        tmp,
        env=env_name,
        fps=get_spec(env_name).fps,
        obs_keys=["obs"],
        action_keys=["action"],
        attrs={
            "source": f"expert of {env_name}",
            "noise": noise,
            "record_clean": record_clean,
            "mistakes": mistakes,
            "seed0": seed,
            "successful_only": successful_only,
            **(
                {
                    "takeover_policies": list(takeover.policies),
                    "takeover_share": takeover.share,
                    "takeover_max_steps": takeover.max_steps,
                }
                if takeover
                else {}
            ),
        },
    )
    modes: dict[int, int] = {}
    successes = taken_over = tried = 0
    interrupted = False
    # A refused write names the output, not its temporary, and leaves nothing behind.
    with naming(out, temporary=tmp, writes_only=True):
        try:
            # One pool for every seed: with `successful_only` the seeds go on past
            # `episodes` until enough are kept (forking again once the store's compressor
            # threads run could hang a worker). Results come in seed order, so which seeds
            # are kept does not depend on the workers.
            tries = MAX_TRIES_PER_EPISODE * episodes if successful_only else episodes
            seeds = range(seed, seed + tries)
            for ep in _episodes(env_name, seeds, noise, workers, record_clean, mistakes, takeover):
                tried += 1
                successes += ep.success
                if not successful_only or ep.success:
                    _append(store, ep)
                    taken_over += ep.lead_in > 0
                    modes[ep.mode] = modes.get(ep.mode, 0) + 1
                    if progress:
                        progress(store.n_episodes, episodes)
                if store.n_episodes == episodes:
                    break
            if store.n_episodes < episodes:
                raise UsageError(
                    f"the expert of {env_name} completed {successes} of {tried} episodes:"
                    f" too few to keep {episodes} successful ones"
                )
        except KeyboardInterrupt:
            interrupted = True
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            store.close()
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    n = store.n_episodes
    if n == 0:
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        replace_path(tmp, out)
    summary = CollectSummary(
        path=str(out),
        episodes=n,
        steps=store.n_steps,
        success_rate=successes / tried if tried else 0.0,
        mode_counts=dict(sorted(modes.items())),
        interrupted=interrupted,
        taken_over=taken_over,
        tried=tried,
    )
    if interrupted:
        raise CollectInterrupted(summary)
    return summary


def _append(store: EpisodeStore, ep: ExpertEpisode) -> None:
    store.append_episode(
        {"obs": ep.obs, "action": ep.actions},
        {
            "mode": np.int64(ep.mode),
            "env_mode": np.int64(ep.env_mode),
            "success": np.bool_(ep.success),
            "seed": np.int64(ep.seed),
            "lead_in": np.int64(ep.lead_in),
        },
    )


class CollectInterrupted(KeyboardInterrupt):
    """Ctrl-C during a collection; `summary` says what was kept."""

    def __init__(self, summary: CollectSummary) -> None:
        super().__init__(
            f"interrupted: kept {summary.episodes} finished episodes in {summary.path}"
        )
        self.summary = summary
