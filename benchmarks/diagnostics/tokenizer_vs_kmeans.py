"""A run's residual-VQ tokenizer against k-means (BeT's tokenizer) with as many clusters as
the tokenizer has code combinations, on the same held-out action chunks.

    python benchmarks/diagnostics/tokenizer_vs_kmeans.py RUN [--json]

k-means is fitted on the tokenizer's training chunks and scored on its held-out episodes;
both figures are mean absolute error per action dimension, in action units (pixels for PushT).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from vqbet_cli.artifacts.runs import TOKENIZER, load_run_config
from vqbet_cli.artifacts.tokenizer import load_tokenizer
from vqbet_cli.data.demonstrations import load_demonstrations, split_episodes, tokenizer_chunks
from vqbet_cli.models.rvq import kmeans
from vqbet_cli.train.stages import tokenizer_metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    options = parser.parse_args()
    cfg = load_run_config(options.run)
    tok, _ = load_tokenizer(options.run / TOKENIZER)
    demos = load_demonstrations(cfg.data)
    train_eps, hold_eps = split_episodes(
        demos.n_episodes, cfg.tokenizer.holdout_fraction, cfg.tokenizer.seed
    )
    train = tokenizer_chunks(demos, train_eps, tok.cfg.chunk)
    hold = tokenizer_chunks(demos, hold_eps, tok.cfg.chunk)
    k = tok.cfg.codebook_size**tok.cfg.layers
    flat_train = torch.from_numpy(train.reshape(len(train), -1)).double()
    flat_hold = torch.from_numpy(hold.reshape(len(hold), -1)).double()
    centroids = kmeans(
        flat_train, k, iters=50, generator=torch.Generator().manual_seed(options.seed)
    )
    nearest = centroids[torch.cdist(flat_hold, centroids).argmin(dim=1)]
    kmeans_l1 = float((nearest - flat_hold).abs().mean())
    vq = tokenizer_metrics(tok, hold)
    report = {
        "run": str(options.run),
        "holdout_chunks": int(len(hold)),
        "code_combinations": k,
        "rvq_l1": vq["recon_l1"],
        "kmeans_l1": kmeans_l1,
        "ratio": vq["recon_l1"] / kmeans_l1,
        "codes_used_per_layer": [layer["codes_used"] for layer in vq["layers"]],
        "distinct_code_combinations": vq["distinct_code_combinations"],
    }
    print(
        json.dumps(report, indent=2)
        if options.json
        else "\n".join(f"{key:>28}: {value}" for key, value in report.items())
    )


if __name__ == "__main__":
    main()
