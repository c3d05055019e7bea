"""`vqbet deploy`: closed-loop control of a real or simulated robot."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import (
    BACKEND_HELP,
    DEFAULT_BACKEND,
    DEFAULT_DTYPE,
    DTYPE_HELP,
    GOAL_DATA_HELP,
    GOALS_HELP,
    check_goal_options,
    err,
    out,
    print_json,
    progress_bar,
)
from vqbet_cli.cli.threads import use_threads

HELP = """Run a policy closed loop on a robot: Hello Robot Stretch, or sim:<env> (any registered
environment, for rehearsal).

Every command passes the robot config's safety limits; nothing is sent while the runstop is
engaged; a watchdog stops the robot if the policy or the driver stalls; Ctrl-C stops the
robot, then closes the recording. Hardware asks for confirmation before it moves (--yes
skips the question). See docs/deploy.md.

Example: vqbet deploy --robot sim:pusht --policy zoo:pusht --episodes 5 --hz 10 --yes"""


def register(app: typer.Typer) -> None:
    app.command("deploy", help=HELP)(deploy)


def deploy(
    robot: str = typer.Option(..., "--robot", help="stretch or sim:<env>."),
    policy: str = typer.Option(..., "--policy", help="A policy folder, run directory or zoo:NAME."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or auto."),
    hz: float = typer.Option(10.0, "--hz", help="Control rate."),
    action_horizon: int = typer.Option(
        None,
        "--action-horizon",
        help="1: closed loop; k > 1: execute k actions per prediction (default: the"
        " policy's; closed loop except for diffusion policies).",
    ),
    episodes: int = typer.Option(1, "--episodes", help="Episodes to run."),
    seed: int = typer.Option(100000, "--seed", help="Episode i is seed+i (sim: its reset)."),
    max_seconds: float = typer.Option(None, "--max-seconds", help="Time limit per episode."),
    max_steps: int = typer.Option(None, "--max-steps", help="Step limit per episode."),
    record: Path = typer.Option(None, "--record", help="Write the episodes to this store."),
    force: bool = typer.Option(False, "--force", help="Replace an existing recording."),
    robot_config: Path = typer.Option(
        None, "--robot-config", help="Robot config YAML (limits, driver options)."
    ),
    on_miss: str = typer.Option(
        "hold", "--on-miss", help="On a deadline miss: hold (resend the last action), skip, stop."
    ),
    max_misses: int = typer.Option(3, "--max-misses", help="--on-miss stop: misses in a row."),
    watchdog: float = typer.Option(
        None, "--watchdog", help="Stop the robot after this many silent seconds (default 0.5)."
    ),
    max_stale: int = typer.Option(
        None,
        "--max-stale",
        help="Stop the robot after this many repeated readings in a row (default: as many"
        " periods as the watchdog allows).",
    ),
    duration: float = typer.Option(
        None, "--duration", help="Start no episode after this many seconds of the run."
    ),
    threads: int = typer.Option(
        1, "--threads", help="torch CPU threads (1: steadiest latency at batch 1)."
    ),
    dtype: str = typer.Option(DEFAULT_DTYPE, "--dtype", help=DTYPE_HELP),
    backend: str = typer.Option(DEFAULT_BACKEND, "--backend", help=BACKEND_HELP),
    goals: str = typer.Option(None, "--goals", help=f"{GOALS_HELP} Simulated robots."),
    goal_data: Path = typer.Option(None, "--goal-data", help=GOAL_DATA_HELP),
    dry_run: bool = typer.Option(False, "--dry-run", help="Compute and log actions, send none."),
    yes: bool = typer.Option(False, "--yes", help="Skip the confirmation prompt."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    from vqbet_cli.artifacts.loader import default_sampling, load_policy
    from vqbet_cli.artifacts.zoo import resolve_policy_path
    from vqbet_cli.robots.drivers import is_simulated, make_robot
    from vqbet_cli.robots.interface import check_policy_fits
    from vqbet_cli.robots.loop import LoopConfig, run_deployment
    from vqbet_cli.signals import sigterm_as_interrupt

    cfg = LoopConfig(
        hz=hz,
        episodes=episodes,
        seed=seed,
        max_seconds=max_seconds,
        max_steps=max_steps,
        on_miss=on_miss,
        max_misses=max_misses,
        watchdog_s=watchdog,
        max_stale=max_stale,
        duration_s=duration,
        dry_run=dry_run,
    )
    cfg.validate()
    # One thread by default: at batch 1 a small network gains nothing from intra-op
    # threads, and threads competing with other work on the CPU make latency spike.
    use_threads(threads, dtype, backend)
    root = resolve_policy_path(policy)
    overrides: dict[str, Any] = {}
    if action_horizon == 1:
        overrides = {"chunk_mode": "average"}
    elif action_horizon is not None:
        overrides = {"chunk_mode": "receding", "action_horizon": action_horizon}
    loaded = load_policy(
        root,
        device=device,
        sampling=default_sampling(root, **overrides),
        dtype=dtype,
        backend=backend,
    )
    commanded = _commanded_goals(loaded, robot, goals, goal_data, seed, episodes)
    bot = make_robot(robot, robot_config)
    recording = None if record is None else _recording(record, bot, cfg, force, policy, dtype)
    try:
        with sigterm_as_interrupt(), bot:
            check_policy_fits(bot.spec, loaded)
            if not (is_simulated(robot) or dry_run or yes):
                _confirm(robot, policy, hz)
            with progress_bar("deploying", episodes) as bar:
                summary = run_deployment(
                    bot,
                    loaded,
                    cfg,
                    recording,
                    progress=lambda done, _: bar.update(done),
                    goals=commanded,
                )
    except BaseException:
        if recording is not None and not recording.closed:
            recording.discard()
        raise
    report = {
        **summary.as_dict(),
        "inference_dtype": dtype,
        "inference_backend": loaded.active_backend,
    }
    if json_out:
        print_json(report)
    else:
        _print_summary(report)
    if summary.stopped_by:
        from vqbet_cli.errors import RobotError

        raise RobotError(f"the robot was stopped for safety: {summary.stopped_by}")


def _commanded_goals(
    policy: Any, robot: str, goals: str | None, data: Path | None, seed: int, episodes: int
) -> Any:
    """A goal-conditioned policy's goals, one per episode, or one clear refusal before a
    robot is touched (commanded goals need a simulated robot, whose scene they set)."""
    from vqbet_cli.errors import UsageError
    from vqbet_cli.evaluate.rollouts import check_goals
    from vqbet_cli.models.policy import refuse_goal_conditioned
    from vqbet_cli.robots.drivers import SIM_PREFIX, is_simulated

    check_goal_options(goals, data)
    if not is_simulated(robot):
        refuse_goal_conditioned(policy, f"deploying on {robot}")
        if goals is not None:
            raise UsageError(f"--goals commands a simulated robot's scene; {robot} takes none")
        return None
    env = robot[len(SIM_PREFIX) :]
    seeds = list(range(seed, seed + episodes))
    chosen = None
    if goals is not None:
        from vqbet_cli.evaluate.goals import commanded_goals

        chosen, where = commanded_goals(goals, policy, env, seeds, data)
        err.print(f"goals: {where}", highlight=False)
    check_goals(policy, env, seeds, chosen)
    return chosen


def _recording(record: Path, bot: Any, cfg: Any, force: bool, policy: str, dtype: str) -> Any:
    from vqbet_cli.robots.recorder import BackgroundRecording

    return BackgroundRecording(
        record,
        env=bot.spec.env or bot.spec.name,
        hz=cfg.hz,
        force=force,
        attrs={
            "robot": bot.spec.name,
            "policy": policy,
            "dry_run": cfg.dry_run,
            "inference_dtype": dtype,
        },
    )


def _confirm(robot: str, policy: str, hz: float) -> None:
    import sys

    from vqbet_cli.errors import UsageError

    if not sys.stdin.isatty():
        raise UsageError(
            f"refusing to move '{robot}' without confirmation: run in a terminal or pass --yes"
        )
    if not typer.confirm(f"'{robot}' will move under {policy} at {hz:g} Hz. Continue?"):
        raise UsageError("not confirmed; nothing was sent")


def _print_summary(report: dict[str, Any]) -> None:
    from rich.table import Table

    title = f"deploy on {report['robot']}" + (" (dry run)" if report["dry_run"] else "")
    table = Table(title=title)
    table.add_column("what")
    table.add_column("value", justify="right")
    inf, per = report["inference_ms"], report["period_ms"]
    rows = [
        ("episodes / steps", f"{report['episodes']} / {report['steps']} ({report['sent']} sent)"),
        ("inference p50 / p99 (ms)", f"{inf['p50']:.2f} / {inf['p99']:.2f}"),
        ("loop period p50 / p99 (ms)", f"{per['p50']:.1f} / {per['p99']:.1f}"),
        ("jitter p99 (ms)", f"{report['jitter_ms_p99']:.1f}"),
        ("deadline misses", str(report["deadline_misses"])),
        ("stale readings", str(report["stale_readings"])),
        ("limit activations", str(report["limit_activations_total"])),
        ("runstop blocks", str(report["runstop_blocks"])),
    ]
    for name, value in report.get("env_metrics", {}).items():
        if isinstance(value, dict) and "mean" in value:
            rows.append((name, f"{value['mean']:.3f}"))
    rows.append(("recording", report["recording"] or "-"))
    for row in rows:
        table.add_row(*row)
    out.print(table)
    if report["stopped_by"]:
        err.print(f"[bold red]stopped:[/] {report['stopped_by']}")
