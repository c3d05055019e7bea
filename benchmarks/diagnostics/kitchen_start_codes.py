"""How well a Kitchen run's action codes tell the demos' first tasks apart in each episode's
first steps, and how well its policy reads the first task from the observation window there.

    python benchmarks/diagnostics/kitchen_start_codes.py --run runs/kitchen \
        --data runs/data/kitchen.zarr
        [--steps 8] [--draws 5] [--checkpoint STEP]

Every episode starts from the same home posture, so the policy sees one observation window at
t = 0 whatever the first task, and the action it draws there must name the task by its codes
alone: the offset head sees the same window for every task and predicts their average for
tasks that share a code combination. For each step t < --steps of every episode, the
tokenizer's combination for the action chunk from t:

- `collision_share[t]`: of the pairs of episodes whose first tasks differ, the share whose
  combinations at t are identical;
- with a trained policy in the run, `own_primary_p[t]` and `own_secondary_p[t]`: the mean
  probability the policy gives the episode's own codes from the episode's own window
  (teacher forcing; the secondary given the true primary where the heads are
  autoregressive), beside `primary_marginal[t]`, the mean share of episodes that use the
  same primary code at t: what a policy that could not tell the task from the window would
  give;
- `first_action_tasks`: the policy draws `--draws` first actions (codes, decoded, plus the
  offset) from each episode's first window, and each is named after the first task of the
  demo whose first action is nearest; beside `demo_first_tasks`, how often each task comes
  first in the demos. Drawn codes that name the task cannot help if the offset head undoes
  them: an offset learnt on sampled codes (`policy.offset_codes: sampled`) at a window
  that does not tell the tasks apart learns to move every draw to one compromise action.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vqbet_cli.artifacts.policy import load_checkpoint_model, load_policy_folder
from vqbet_cli.artifacts.tokenizer import run_tokenizer
from vqbet_cli.data.demonstrations import chunk_indices, load_demonstrations
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.windows import window_step_indices
from vqbet_cli.envs.kitchen.env import ORDERS, TASKS


def first_tasks(data: str) -> np.ndarray:
    """Each episode's first task (an index into TASKS), from its recorded order."""
    with EpisodeStore.open(data) as store:
        return np.array([ORDERS[int(m)][0] for m in store.meta("mode")])


def task_shares(tasks: np.ndarray) -> dict[str, float]:
    counts = np.bincount(tasks, minlength=len(TASKS)) / len(tasks)
    return {name: round(float(share), 4) for name, share in zip(TASKS, counts, strict=True)}


def first_action_tasks(
    model: torch.nn.Module,
    first_obs: np.ndarray,
    first_actions: np.ndarray,
    tasks: np.ndarray,
    args: argparse.Namespace,
) -> np.ndarray:
    """The first task of the demo whose first action is nearest each first action the
    policy draws, `args.draws` draws per episode."""
    windows = np.repeat(first_obs[:, None], model.obs_window, axis=1)
    obs = torch.from_numpy(windows).repeat_interleave(args.draws, dim=0)
    generator = torch.Generator().manual_seed(args.seed)
    uniforms = torch.rand(len(obs), model.random_numbers, generator=generator)
    with torch.no_grad():
        actions = model.predict(obs, uniforms=uniforms)[0][:, 0].numpy()
    distances = ((actions[:, None] - first_actions[None]) ** 2).sum(-1)
    return tasks[distances.argmin(1)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--data", required=True)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--draws", type=int, default=5, help="first actions per episode")
    parser.add_argument("--checkpoint", type=int, default=None, help="a run's training step")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    demos = load_demonstrations(args.data)
    tasks = first_tasks(args.data)
    tok, _ = run_tokenizer(args.run)
    tok = tok.float()
    model = None
    if args.checkpoint is not None:
        model = load_checkpoint_model(args.run, args.checkpoint)[0].float().eval()
    elif (args.run / "policy" / "manifest.json").exists():
        model = load_policy_folder(args.run)[0].float().eval()
    starts = demos.episode_starts
    episodes = np.arange(len(starts))
    cross_task = tasks[:, None] != tasks[None]
    result: dict[str, object] = {
        "run": str(args.run),
        "data": args.data,
        "episodes": len(starts),
        "codebook_size": tok.cfg.codebook_size,
        "layers": tok.cfg.layers,
    }
    rows: dict[str, list[float]] = {"collision_share": []}
    if model is not None:
        rows.update(own_primary_p=[], own_secondary_p=[], primary_marginal=[])
    for step in range(args.steps):
        where = np.stack([episodes, np.full(len(starts), step)], axis=1)
        rows_of_chunks = chunk_indices(demos.episode_ends, where, tok.cfg.chunk)
        chunks = torch.from_numpy(demos.actions[rows_of_chunks])
        with torch.no_grad():
            codes = tok.encode(chunks)
        combo = codes.numpy() @ (tok.cfg.codebook_size ** np.arange(tok.cfg.layers))
        same = combo[:, None] == combo[None]
        rows["collision_share"].append(float((same & cross_task).sum() / cross_task.sum()))
        if model is None:
            continue
        # The window ending at `step`, its first observation repeated before the start.
        ends_at_step = np.stack([episodes, np.full(len(starts), step - model.obs_window + 1)], 1)
        window_rows = window_step_indices(demos.episode_ends, ends_at_step, model.obs_window)
        windows = torch.from_numpy(demos.obs[window_rows])
        with torch.no_grad():
            logits = model.code_heads.logits(model.features(windows)[:, -1], codes)
        own = [
            F.softmax(lg, -1).gather(1, codes[:, i : i + 1]).mean() for i, lg in enumerate(logits)
        ]
        primary = codes[:, 0].numpy()
        rows["own_primary_p"].append(float(own[0]))
        rows["own_secondary_p"].append(float(own[1]) if len(own) > 1 else float("nan"))
        rows["primary_marginal"].append(float((primary[:, None] == primary[None]).mean()))
    result.update({key: [round(v, 4) for v in values] for key, values in rows.items()})
    if model is not None:
        result["checkpoint"] = args.checkpoint
        result["demo_first_tasks"] = task_shares(tasks)
        result["first_action_tasks"] = task_shares(
            first_action_tasks(model, demos.obs[starts], demos.actions[starts], tasks, args)
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
