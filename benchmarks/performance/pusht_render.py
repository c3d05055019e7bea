"""Render speed of the PushT rasterizer and its difference from the recorded demo frames.

Also the time of one environment step in each observation mode (the image mode draws a
96x96 frame every step).

python benchmarks/performance/pusht_render.py [PATH] [--frames 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.pusht.env import PushTEnv
from vqbet_cli.envs.pusht.render import render_pusht

DEFAULT = Path(__file__).resolve().parents[3] / "shared/data/pusht/pusht_cchi_v7_replay.zarr"


def median_ms(size: int, states: np.ndarray) -> float:
    times = []
    for state in states:
        start = time.perf_counter()
        render_pusht(state[:2], state[2:], size=size)
        times.append((time.perf_counter() - start) * 1000)
    return statistics.median(times)


def step_ms(obs_mode: str, steps: int = 200) -> float:
    """Median time of one step from seed 0 under random in-world targets."""
    env = PushTEnv(obs_mode=obs_mode)
    env.reset(seed=0)
    targets = np.random.default_rng(0).uniform(50.0, 450.0, size=(steps, 2))
    times = []
    for target in targets:
        start = time.perf_counter()
        env.step(target)
        times.append((time.perf_counter() - start) * 1000)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    store = EpisodeStore.open(options.path)
    index = np.linspace(0, store.n_steps - 1, options.frames).astype(int)
    states = store.read("state")[index].astype(np.float64)
    images = store.array("img").get_orthogonal_selection((index,))
    diffs = [
        np.abs(render_pusht(s[:2], s[2:], size=96).astype(np.float64) - img).mean()
        for s, img in zip(states, images, strict=True)
    ]
    report = {
        "frames": len(index),
        "mean_abs_diff_96px": float(np.mean(diffs)),
        "render_ms_p50_96px": median_ms(96, states),
        "render_ms_p50_512px": median_ms(512, states),
        "step_ms_p50_keypoints": step_ms("keypoints"),
        "step_ms_p50_image": step_ms("image"),
    }
    print(
        json.dumps(report, indent=2)
        if options.json
        else "\n".join(f"{k:>22}: {v:.4g}" for k, v in report.items())
    )


if __name__ == "__main__":
    main()
