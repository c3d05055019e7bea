"""`vqbet rollout`: run a policy and save its episodes in the episode-store format."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import (
    BACKEND_HELP,
    DEFAULT_BACKEND,
    DEFAULT_DTYPE,
    DTYPE_HELP,
    GOAL_DATA_HELP,
    GOALS_HELP,
    MASK_HELP,
    check_goal_options,
    out,
    progress_bar,
    require_at_least,
)
from vqbet_cli.cli.threads import THREADS_HELP, use_threads

HELP = """Roll a policy out and save each episode's trajectory as an episode store.

The store holds the observations, the actions applied, the environment state and the
reward of every step, with the seed of each episode as metadata.

With --video, the episodes are also rendered one after another into an .mp4 (needs the
`video` extra) or a .gif, each frame marked with the step, the score and the codes the
policy chose.

Example: vqbet rollout --policy zoo:pusht --episodes 2 --out rollouts.zarr --video pusht.gif"""


# The per-episode results printed after a rollout, where the environment reports them.
SHOWN_INFO = ("coverage", "n_placed", "mode")


def register(app: typer.Typer) -> None:
    app.command("rollout", help=HELP)(rollout)


def rollout(
    run: Path = typer.Option(None, "--run", help="Run directory (default: the newest)."),
    policy: str = typer.Option(None, "--policy", help="A policy folder or zoo:NAME."),
    env: str = typer.Option(None, "--env", help="Environment (default: the policy's)."),
    episodes: int = typer.Option(1, "--episodes", help="Number of episodes."),
    dest: Path = typer.Option(None, "--out", help="Episode store to write (.zarr)."),
    seed: int = typer.Option(100000, "--seed", help="First environment seed."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, mps or auto."),
    temperature: float = typer.Option(None, "--temperature", help="Code sampling temperature."),
    chunk_mode: str = typer.Option(None, "--chunk-mode", help="average or receding."),
    sample_seed: int = typer.Option(None, "--sample-seed", help="Seed of the policy's sampling."),
    mask_dead_codes: bool = typer.Option(
        None, "--mask-dead-codes/--no-mask-dead-codes", help=MASK_HELP
    ),
    video: Path = typer.Option(
        None,
        "--video",
        help="Also write the episodes as a video (.mp4 or .gif) with step, score and codes.",
    ),
    size: int = typer.Option(256, "--size", help="Video frame size in pixels."),
    goals: str = typer.Option(None, "--goals", help=GOALS_HELP),
    goal_data: Path = typer.Option(None, "--goal-data", help=GOAL_DATA_HELP),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    dtype: str = typer.Option(DEFAULT_DTYPE, "--dtype", help=DTYPE_HELP),
    backend: str = typer.Option(DEFAULT_BACKEND, "--backend", help=BACKEND_HELP),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
) -> None:
    from vqbet_cli.artifacts.files import ensure_writable_target
    from vqbet_cli.cli.evaluate import open_policy, sampling_options
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError
    from vqbet_cli.evaluate.rollouts import run_episodes

    if dest is None and video is None:
        raise UsageError("pass --out (an episode store), --video, or both")
    require_at_least(1, episodes=episodes)
    require_at_least(0, seed=seed, sample_seed=sample_seed)
    use_threads(threads, dtype, backend)
    if dest is not None:
        ensure_writable_target(dest, force)
    if video is not None:
        check_video_target(video, force)
        if size < 16:
            raise UsageError("--size must be >= 16 pixels")
    sampling = sampling_options(temperature, chunk_mode, None, sample_seed, mask_dead_codes)
    check_goal_options(goals, goal_data)
    loaded, env, _ = open_policy(run, policy, device, sampling, env, dtype=dtype, backend=backend)
    seeds = list(range(seed, seed + episodes))
    commanded = None
    if goals is not None:
        from vqbet_cli.console import err
        from vqbet_cli.evaluate.goals import commanded_goals

        commanded, where = commanded_goals(goals, loaded, env, seeds, goal_data)
        err.print(f"goals: {where}", highlight=False)
    with progress_bar("rolling out", total=episodes) as bar:
        results = run_episodes(
            loaded,
            env,
            seeds,
            record=True,
            render_size=size if video is not None else None,
            progress=lambda done, total: bar.update(done, total),
            goals=commanded,
        )
    if dest is not None:
        _write_store(dest, force, env, loaded.info.get("path"), results, commanded)
    if video is not None:
        from vqbet_cli.evaluate.video import episode_frames, write_video

        fps = get_spec(env).fps or 10.0
        write_video(episode_frames(results, get_spec(env).score), video, fps)
    for episode in results:
        shown = {k: v for k, v in episode.summary().items() if k in SHOWN_INFO}
        details = ", ".join(
            f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()
        )
        out.print(f"seed {episode.seed}: {episode.steps} steps, {details}", highlight=False)
    for written in (dest, video):
        if written is not None:
            out.print(f"wrote {written}", highlight=False)


def check_video_target(path: Path, force: bool) -> None:
    """Refuse an unknown video format, or an existing file without --force, before rolling out."""
    from vqbet_cli.artifacts.files import ensure_writable_target
    from vqbet_cli.errors import UsageError
    from vqbet_cli.evaluate.video import SUFFIXES

    if path.suffix.lower() not in SUFFIXES:
        raise UsageError(f"{path}: videos are {', '.join(SUFFIXES)}")
    ensure_writable_target(path, force)


def _write_store(
    dest: Path,
    force: bool,
    env: str,
    policy: str | None,
    results: list,
    goals: list | None = None,
) -> None:
    """The rolled-out episodes as an episode store; with commanded goals, its `source`
    attribute keeps each episode's command (seed and reset options), which `vqbet eval
    --goals` files take."""
    import numpy as np

    from vqbet_cli import observations
    from vqbet_cli.artifacts.files import atomic_directory
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.registry import get_spec

    with (
        atomic_directory(dest, force=force) as tmp,
        EpisodeStore.create(
            tmp,
            env=env,
            fps=get_spec(env).fps,
            obs_keys=["obs"],
            action_keys=["action"],
            image_keys=observations.image_keys(observations.episode_arrays(results[0].obs[:1]))
            if results and results[0].obs
            else (),
            attrs={"source": _source(policy, goals)},
        ) as store,
    ):
        for episode in results:
            data = {
                # With named parts (cameras), each part under its name beside `obs`.
                **observations.episode_arrays(episode.obs),
                "action": np.stack(episode.actions),
                "reward": np.asarray(episode.rewards, dtype=np.float32),
            }
            if episode.states:
                data["state"] = np.stack(episode.states).astype(np.float32)
            meta = {"seed": np.int64(episode.seed), "success": np.bool_(episode.success)}
            if "mode" in episode.final_info:
                meta["mode"] = np.int64(episode.final_info["mode"])
            store.append_episode(data, meta=meta)


def _source(policy: str | None, goals: list | None) -> dict:
    source: dict = {"format": "rollout", "policy": policy}
    if goals is not None:
        source["goals"] = [{"seed": goal.seed, "command": goal.command} for goal in goals]
    return source
