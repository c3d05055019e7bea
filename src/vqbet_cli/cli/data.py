"""`vqbet data`: inspect, validate, import, export, download, replay and collect episode stores."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import out, print_json, progress_bar

app = typer.Typer(
    help="Datasets: inspect, validate, import, export, download, replay and collect stores.",
    no_args_is_help=True,
)

PathArg = typer.Argument(
    ..., help="Path of an episode store (a Zarr directory).", show_default=False
)


def _fmt(value: float) -> str:
    return f"{value:.4g}"


@app.command("inspect")
def inspect_store(
    path: Path = PathArg,
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """Episodes, steps, lengths and per-key shape, dtype and min/max/mean/std.

    Example: vqbet data inspect ../shared/data/pusht/pusht_cchi_v7_replay.zarr --json
    """
    from vqbet_cli.data.stats import store_stats
    from vqbet_cli.data.store import EpisodeStore

    store = EpisodeStore.open(path)
    with progress_bar("statistics", total=store.n_steps * len(store.keys)) as bar:
        stats = store_stats(store, progress=bar.advance)
    lengths = store.lengths
    roles = {key: role for role in ("obs", "action", "goal", "image") for key in store.role(role)}
    summary = {
        "path": str(path),
        "format": store.attrs.get("format", "diffusion-policy (no attributes)"),
        "env": store.env,
        "fps": store.fps,
        "episodes": store.n_episodes,
        "steps": store.n_steps,
        "length": {
            "min": int(lengths.min()) if len(lengths) else 0,
            "mean": float(lengths.mean()) if len(lengths) else 0.0,
            "max": int(lengths.max()) if len(lengths) else 0,
        },
        "keys": {key: {"role": roles.get(key), **s.to_json()} for key, s in stats.items()},
        "meta_keys": store.meta_keys,
    }
    if as_json:
        print_json(summary)
        return
    from rich.table import Table

    length = summary["length"]
    out.print(
        f"[bold]{path}[/]  format {summary['format']}  env {store.env or '-'}  "
        f"fps {store.fps or '-'}\n{store.n_episodes} episodes, {store.n_steps} steps; "
        f"length min {length['min']} / mean {length['mean']:.1f} / max {length['max']}"
    )
    table = Table("key", "role", "shape", "dtype", "min", "max", "mean", "std", "non-finite")
    for key, s in stats.items():
        table.add_row(
            key,
            roles.get(key) or "-",
            str(s.shape),
            s.dtype,
            _fmt(s.min),
            _fmt(s.max),
            _fmt(s.mean),
            _fmt(s.std),
            str(s.nonfinite),
        )
    out.print(table)


@app.command("validate")
def validate(
    path: Path = PathArg,
    as_json: bool = typer.Option(False, "--json", help="Print the problems as JSON."),
) -> None:
    """Check layout, chunk files, decodability, dtypes and values; report every problem.

    Exit code 0 when the store is valid, 3 when it has problems.

    Example: vqbet data validate kitchen.zarr
    """
    from vqbet_cli.data.store import EpisodeStore, open_zarr_group
    from vqbet_cli.data.validate import validate_store
    from vqbet_cli.errors import DataError

    group = open_zarr_group(path)
    total = (
        sum(group["data"][k].shape[0] for k in group["data"].array_keys()) if "data" in group else 0
    )
    with progress_bar("validating", total=total) as bar:
        problems = validate_store(path, progress=bar.advance)
    if as_json:
        print_json(
            {
                "path": str(path),
                "valid": not problems,
                "problems": [{"where": p.where, "what": p.what} for p in problems],
            }
        )
    elif problems:
        for problem in problems:
            out.print(f"- {problem}", markup=False, highlight=False)
    if problems:
        raise DataError(f"{path}: {len(problems)} problem(s) found")
    if not as_json:
        store = EpisodeStore.open(path)
        out.print(
            f"{path}: valid ({store.n_episodes} episodes, {store.n_steps} steps)",
            markup=False,
            highlight=False,
        )


def _pairs(text: str | None, option: str) -> dict[str, str]:
    """`a=b,c=d` as {a: b, c: d}; anything else refused in one line."""
    from vqbet_cli.errors import UsageError

    pairs: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise UsageError(f"{option}: '{item}' is not NAME=KEY")
        pairs[name.strip()] = value.strip()
    return pairs


@app.command("import")
def import_data(
    source: Path = typer.Argument(..., help="The dataset to import.", show_default=False),
    fmt: str = typer.Option(
        ...,
        "--format",
        help="Source format: diffusion-policy, npz, lerobot, robomimic, bet-kitchen, d4rl or "
        "gpt-driver.",
    ),
    dest: Path = typer.Option(..., "--out", help="The episode store to write (.zarr)."),
    env: str = typer.Option(
        None, "--env", help="Environment name to record (npz and lerobot only)."
    ),
    fps: float = typer.Option(None, "--fps", help="Control rate to record (npz only)."),
    layout: str = typer.Option(
        None, "--layout", help="bet-kitchen: auto, time-major or episode-major (default auto)."
    ),
    filter_key: str = typer.Option(
        None, "--filter", help="robomimic: import only the demos of this mask (train, valid...)."
    ),
    rename: str = typer.Option(
        None,
        "--rename",
        help="lerobot: store keys for features, comma-separated FEATURE=KEY "
        "(observation.image=img,observation.state=agent_pos).",
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
) -> None:
    """Import a foreign dataset into an episode store, checking every value on the way.

    diffusion-policy: a Diffusion Policy replay buffer; PushT buffers also get `obs`, the 9
    keypoints flattened (x0, y0, x1, y1, ...) followed by the agent x, y (20 numbers).

    npz: time-major arrays plus `episode_ends` (cumulative) or `episode_lengths`.

    lerobot: a local LeRobotDataset v3 directory (meta/, data/, videos/); feature names are
    kept, camera streams decoded from mp4 (needs the lerobot extra: pyarrow and PyAV).

    robomimic: an HDF5 file (data/demo_N/obs/..., actions), every demo or one mask's.

    bet-kitchen: a folder with the relay-kitchen arrays (observations_seq.npy, actions_seq.npy,
    existence_mask.npy); d4rl: a D4RL or Minari Franka Kitchen HDF5 file (needs h5py). Both
    give the 30-number kitchen state as `obs` and the 9-number `action`.

    gpt-driver: GPT-Driver's nuScenes planning samples as JSON Lines (a .jsonl file or a
    folder of them, one sample per line); each scene becomes an episode of driving tokens.

    Example: vqbet data import ../shared/data/pusht/pusht_cchi_v7_replay.zarr
    --format diffusion-policy --out pusht.zarr
    """
    from vqbet_cli.envs.registry import get_importer
    from vqbet_cli.errors import UsageError

    importer = get_importer(fmt)
    extra: dict[str, object] = {}
    if fmt == "npz":
        extra = {"env": env, "fps": fps}
    elif fmt == "lerobot":
        extra = {"env": env, "rename": _pairs(rename, "--rename")}
        if fps:
            raise UsageError("--fps applies to --format npz only (LeRobot records its fps)")
    elif env or fps:
        raise UsageError("--env and --fps apply to --format npz and lerobot only")
    if rename is not None and fmt != "lerobot":
        raise UsageError("--rename applies to --format lerobot only")
    if layout is not None:
        if fmt != "bet-kitchen":
            raise UsageError("--layout applies to --format bet-kitchen only")
        extra["layout"] = layout
    if filter_key is not None:
        if fmt != "robomimic":
            raise UsageError("--filter applies to --format robomimic only")
        extra["filter_key"] = filter_key
    with progress_bar("importing", total=None) as bar:
        result = importer(
            source, dest, force=force, progress=lambda done, total: bar.update(done, total), **extra
        )
    out.print(
        f"wrote {result.path}: {result.episodes} episodes, {result.steps} steps, "
        f"keys {', '.join(result.keys)}",
        markup=False,
        highlight=False,
    )
    # Some importers add what the user should know about the data (objects left out...).
    for note in getattr(result, "notes", ()):
        out.print(note, markup=False, highlight=False)


@app.command("export")
def export_data(
    path: Path = PathArg,
    fmt: str = typer.Option(..., "--format", help="Target format: lerobot (LeRobotDataset v3)."),
    dest: Path = typer.Option(..., "--out", help="The dataset directory to write."),
    fps: float = typer.Option(None, "--fps", help="Frame rate, where the store records none."),
    codec: str = typer.Option("h264", "--codec", help="Camera streams' codec: h264, av1, hevc."),
    crf: int = typer.Option(18, "--crf", help="Video quality (lower: closer to the pixels)."),
    robot_type: str = typer.Option(
        None, "--robot-type", help="info.json's robot_type (default: the store's env)."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
) -> None:
    """Write an episode store in another tool's format, so its tools can read it.

    lerobot: a LeRobotDataset v3 directory that LeRobot's `LeRobotDataset(repo_id,
    root=DIR)` loads: `action`, `observation.state` (from `state` or `obs`),
    `observation.<key>` for other numbers, `observation.images.<key>` for cameras (mp4).

    Example: vqbet data export ../shared/data/pusht/pusht_cchi_v7_replay.zarr
    --format lerobot --out pusht-lerobot
    """
    from vqbet_cli.errors import UnknownNameError

    if fmt != "lerobot":
        raise UnknownNameError("export format", fmt, ["lerobot"])
    from vqbet_cli.data.lerobot_export import export_lerobot

    with progress_bar("exporting", total=None) as bar:
        result = export_lerobot(
            path,
            dest,
            force=force,
            progress=lambda done, total: bar.update(done, total),
            fps=fps,
            codec=codec,
            crf=crf,
            robot_type=robot_type,
        )
    out.print(
        f"wrote {result.path}: {result.episodes} episodes, {result.frames} frames, "
        f"features {', '.join(result.features)}",
        markup=False,
        highlight=False,
    )


@app.command("download")
def download(
    name: str = typer.Argument(..., help="Dataset name (pusht).", show_default=False),
    out_dir: Path = typer.Option(..., "--out", help="Folder to put the dataset in."),
    url: str = typer.Option(None, "--url", help="Fetch from this URL instead (a mirror)."),
    sha256: str = typer.Option(None, "--sha256", help="Expected sha256 of the archive."),
    force: bool = typer.Option(False, "--force", help="Replace an existing dataset."),
) -> None:
    """Fetch a published dataset: resumable, hash-checked, extracted atomically.

    An interrupted download resumes where it stopped when run again.

    Example: vqbet data download pusht --out data/
    """
    from pathlib import PurePosixPath

    from vqbet_cli.artifacts.files import ensure_writable_target
    from vqbet_cli.data.download import download_dataset
    from vqbet_cli.envs.registry import dataset_source

    dataset = dataset_source(name)
    ensure_writable_target(out_dir / PurePosixPath(dataset.member).name, force)
    with progress_bar(f"{dataset.name} from {url or dataset.url}", total=None, unit="bytes") as bar:
        result = download_dataset(
            dataset,
            out_dir,
            url=url,
            sha256=sha256,
            force=force,
            progress=lambda done, total: bar.update(done, total),
        )
    out.print(
        f"wrote {result.path} (archive sha256 {result.archive_sha256})",
        markup=False,
        highlight=False,
    )


@app.command("replay")
def replay(
    path: Path = PathArg,
    env: str = typer.Option(..., "--env", help="Environment to replay in (pusht)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """Replay every episode's recorded actions from its recorded first state.

    Reports how far the replayed block ends from the recorded one (median, p95, max, in
    pixels) and the coverage after the last action: a check that the physics match.

    Example: vqbet data replay ../shared/data/pusht/pusht_cchi_v7_replay.zarr --env pusht
    """
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.envs.replay import replay_store

    get_spec(env)  # an unknown name fails before any data is read
    store = EpisodeStore.open(path)
    with progress_bar("replaying", total=store.n_episodes) as bar:
        report = replay_store(store, env, progress=lambda done, total: bar.update(done, total))
    summary = report.summary()
    if as_json:
        print_json(summary)
        return
    from rich.table import Table

    table = Table(
        "episodes",
        "median block err (px)",
        "p95 (px)",
        "max (px)",
        "median final coverage",
        "matching",
        title=f"replay of {path} in {env}",
    )
    table.add_row(
        str(summary["episodes"]),
        f"{summary['median_block_err_px']:.2e}",
        f"{summary['p95_block_err_px']:.2e}",
        f"{summary['max_block_err_px']:.3g}",
        f"{summary['median_final_coverage']:.4f}",
        f"{summary['matching_episodes']} within {summary['matching_tolerance_px']} px",
    )
    out.print(table)
    worst = ", ".join(
        f"{w['episode']} ({w['block_err_px']:.3g} px)" for w in summary["worst_episodes"]
    )
    out.print(f"largest errors: {worst}", markup=False, highlight=False)


@app.command(
    "collect",
    help="""Run an environment's scripted expert and record its episodes.

Episode i starts from seed S+i; the expert's choice of behaviour (BlockPush: which block to
which target first) is stored per episode as meta/mode, with meta/success and meta/seed.
Ctrl-C keeps a valid store with the episodes finished so far.

Example: vqbet data collect --env blockpush --episodes 1000 --out blockpush.zarr""",
)
def collect(
    env: str = typer.Option(..., "--env", help="Environment with a scripted expert."),
    episodes: int = typer.Option(100, "--episodes", help="Number of episodes."),
    dest: Path = typer.Option(..., "--out", help="The episode store to write."),
    seed: int = typer.Option(0, "--seed", help="First seed."),
    noise: float = typer.Option(0.0, "--noise", help="Action noise (std, action units)."),
    record_clean: bool = typer.Option(
        False,
        "--record-clean",
        help="Execute the noisy action but store the expert's noise-free one (demos of recovery).",
    ),
    mistakes: float = typer.Option(
        0.0,
        "--mistakes",
        help="Share of sub-tasks the expert gets wrong on purpose and recovers from; only "
        "the recovery is stored (demos of recovery; BlockPush).",
    ),
    takeover: list[str] = typer.Option(
        [],
        "--takeover",
        help="A trained policy (run, folder or zoo:NAME) that begins a share of the episodes; "
        "the expert takes over and only its steps are stored (demos from the policy's own "
        "mistakes; BlockPush, Kitchen). Repeat for several policies, one drawn per episode.",
    ),
    takeover_share: float = typer.Option(
        0.5, "--takeover-share", help="Share of the episodes the policy begins."
    ),
    takeover_max_steps: int = typer.Option(
        200, "--takeover-max-steps", help="The policy's steps are drawn from 1 .. this."
    ),
    successful_only: bool = typer.Option(
        False,
        "--successful-only",
        help="Store only the episodes the expert completed, running further seeds until "
        "--episodes are kept (meta/seed names them).",
    ),
    workers: int = typer.Option(1, "--workers", help="Worker processes."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    import dataclasses

    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.collect.takeover import Takeover

    with progress_bar("collecting", total=episodes) as bar:
        summary = collect_episodes(
            env,
            dest,
            episodes,
            seed=seed,
            noise=noise,
            workers=workers,
            force=force,
            progress=lambda done, total: bar.update(done, total),
            record_clean=record_clean,
            mistakes=mistakes,
            takeover=(
                Takeover(tuple(takeover), takeover_share, takeover_max_steps) if takeover else None
            ),
            successful_only=successful_only,
        )
    if as_json:
        print_json(dataclasses.asdict(summary))
        return
    modes = ", ".join(f"{m}: {c}" for m, c in summary.mode_counts.items())
    out.print(
        f"wrote {summary.path}: {summary.episodes} episodes, {summary.steps} steps, "
        f"expert success {summary.success_rate:.3f}; episodes per mode {modes}"
        + (f"; {summary.taken_over} begun by a policy" if takeover else "")
        + (f"; kept the successful ones of {summary.tried} run" if successful_only else ""),
        highlight=False,
    )
