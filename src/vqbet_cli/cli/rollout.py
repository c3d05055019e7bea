"""`vqbet rollout`: run a policy and save its episodes in the episode-store format."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import out, progress_bar

HELP = """Roll a policy out and save each episode's trajectory as an episode store.

The store holds the observations, the actions applied, the environment state and the
reward of every step, with the seed of each episode as metadata.

Example: vqbet rollout --policy zoo:pusht --env pusht --episodes 1 --out rollouts.zarr"""


# The per-episode results printed after a rollout, where the environment reports them.
SHOWN_INFO = ("coverage", "n_placed", "mode")


def register(app: typer.Typer) -> None:
    app.command("rollout", help=HELP)(rollout)


def rollout(
    run: Path = typer.Option(None, "--run", help="Run directory (default: the newest)."),
    policy: str = typer.Option(None, "--policy", help="A policy folder or zoo:NAME."),
    env: str = typer.Option(None, "--env", help="Environment (default: the policy's)."),
    episodes: int = typer.Option(1, "--episodes", help="Number of episodes."),
    dest: Path = typer.Option(..., "--out", help="Episode store to write (.zarr)."),
    seed: int = typer.Option(100000, "--seed", help="First environment seed."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, mps or auto."),
    temperature: float = typer.Option(None, "--temperature", help="Code sampling temperature."),
    chunk_mode: str = typer.Option(None, "--chunk-mode", help="average or receding."),
    sample_seed: int = typer.Option(None, "--sample-seed", help="Seed of the policy's sampling."),
    video: Path = typer.Option(None, "--video", help="Write a video (not available yet)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
) -> None:
    import numpy as np

    from vqbet_cli.artifacts import atomic_directory, ensure_writable_target
    from vqbet_cli.cli.evaluate import open_policy, sampling_options
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import NotAvailableError
    from vqbet_cli.evaluate.rollouts import run_episodes

    if video is not None:
        raise NotAvailableError("--video is not available in this version yet")
    ensure_writable_target(dest, force)
    sampling = sampling_options(temperature, chunk_mode, None, sample_seed)
    loaded, env, _ = open_policy(run, policy, device, sampling, env)
    seeds = list(range(seed, seed + episodes))
    with progress_bar("rolling out", total=episodes) as bar:
        results = run_episodes(
            loaded, env, seeds, record=True, progress=lambda done, total: bar.update(done, total)
        )
    with (
        atomic_directory(dest, force=force) as tmp,
        EpisodeStore.create(
            tmp,
            env=env,
            fps=get_spec(env).fps,
            obs_keys=["obs"],
            action_keys=["action"],
            attrs={"source": {"format": "rollout", "policy": loaded.info.get("path")}},
        ) as store,
    ):
        for episode in results:
            data = {
                "obs": np.stack(episode.obs),
                "action": np.stack(episode.actions),
                "reward": np.asarray(episode.rewards, dtype=np.float32),
            }
            if episode.states:
                data["state"] = np.stack(episode.states).astype(np.float32)
            meta = {"seed": np.int64(episode.seed), "success": np.bool_(episode.success)}
            if "mode" in episode.final_info:
                meta["mode"] = np.int64(episode.final_info["mode"])
            store.append_episode(data, meta=meta)
    for episode in results:
        shown = {k: v for k, v in episode.summary().items() if k in SHOWN_INFO}
        details = ", ".join(
            f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()
        )
        out.print(f"seed {episode.seed}: {episode.steps} steps, {details}", highlight=False)
    out.print(f"wrote {dest}", highlight=False)
