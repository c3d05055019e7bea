"""Forward-pass time of the image encoders on the CPU, per kind, batch and thread count.

    python benchmarks/performance/encoder_speed.py [--rounds 7] [--threads 1 2]
        [--batches 1 64] [--kinds compact resnet18] [--size 96] [--crop 84] [--train] [--json]
        [--channels 16 32 64 64] [--traced]

Times `ImageEncoder.forward` in evaluation mode (uint8 images in, center crop, float32
network, features out) for one camera, under `torch.inference_mode()`. Each round times
enough calls to fill about `--seconds` per case, after a warm-up; cases alternate within a
round, so slow spells of a shared machine fall on all of them. The table gives, per kind,
thread count and batch, the p50 of all calls of all rounds (ms per call and per image) and
the median of the rounds' mean call times. `--train` also times a training pass (training
mode, random crops, forward and backward of the features' sum, no optimiser step). `--json`
prints the same as one JSON object. `--traced` also times the networks traced into graphs
(`ImageEncoder.trace_networks`, as a fast `Policy` runs them) beside the eager ones.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
from collections.abc import Callable

import numpy as np
import torch

from vqbet_cli.models.vision import ENCODER_KINDS, EncoderConfig, ImageEncoder, count_parameters
from vqbet_cli.timing.measure import time_calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64])
    parser.add_argument("--kinds", nargs="+", choices=ENCODER_KINDS, default=list(ENCODER_KINDS))
    parser.add_argument("--size", type=int, default=96, help="image height and width")
    parser.add_argument("--crop", type=int, default=84)
    parser.add_argument(
        "--channels", type=int, nargs="+", default=None, help="the compact CNN's channels"
    )
    parser.add_argument("--seconds", type=float, default=0.3, help="timed per case and round")
    parser.add_argument("--train", action="store_true", help="also time forward + backward")
    parser.add_argument("--traced", action="store_true", help="also time traced networks")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    torch.manual_seed(0)
    encoders = {}
    for kind in args.kinds:
        widths = {"channels": tuple(args.channels)} if args.channels else {}
        config = EncoderConfig(
            kind=kind, crop=args.crop, image_size=(args.size, args.size), **widths
        )
        encoders[kind] = ImageEncoder(config, ["camera"])
    generator = torch.Generator().manual_seed(0)
    shape = (args.size, args.size, 3)
    images = {
        batch: {"camera": torch.randint(0, 256, (batch, *shape), generator=generator).byte()}
        for batch in args.batches
    }
    traced = {}
    if args.traced:
        for kind, encoder in encoders.items():
            traced[kind] = copy.deepcopy(encoder).eval()
            if not traced[kind].trace_networks():
                raise SystemExit(f"the {kind} networks could not be traced")
    modes = ["eval"] + (["traced"] if args.traced else []) + (["train"] if args.train else [])
    cases = [(m, kind, batch) for m in modes for kind in args.kinds for batch in args.batches]

    def call(mode: str, kind: str, batch: int) -> Callable[[], None]:
        """One pass of `kind` on `batch` images in `mode`; the encoder is left in that mode."""
        encoder, batch_images = (traced if mode == "traced" else encoders)[kind], images[batch]
        if mode in ("eval", "traced"):
            encoder.eval()

            def forward() -> None:
                with torch.inference_mode():
                    encoder(batch_images)

            return forward
        encoder.train()

        def step() -> None:
            encoder.zero_grad(set_to_none=True)
            encoder(batch_images).sum().backward()

        return step

    results = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        calls = {}
        for case in cases:  # warm-up, and how many calls fill a round's slot
            time_calls(call(*case), 3, warmup=3)
            once = float(np.median(time_calls(call(*case), 3, warmup=0)))
            calls[case] = max(1, min(1000, round(args.seconds / once)))
        rounds: dict[tuple[str, str, int], list[list[float]]] = {case: [] for case in cases}
        for _ in range(args.rounds):
            for case in cases:
                rounds[case].append(time_calls(call(*case), calls[case], warmup=1))
        for case in cases:
            mode, kind, batch = case
            p50 = float(np.median(np.concatenate(rounds[case])))
            means = [float(np.mean(seconds)) for seconds in rounds[case]]
            results.append(
                {
                    "mode": mode,
                    "kind": kind,
                    "threads": threads,
                    "batch": batch,
                    "calls_per_round": calls[case],
                    "ms_per_call_p50": round(p50 * 1e3, 3),
                    "ms_per_image_p50": round(p50 * 1e3 / batch, 3),
                    "ms_per_call_mean": round(float(np.median(means)) * 1e3, 3),
                    "ms_per_call_mean_range": [
                        round(min(means) * 1e3, 3),
                        round(max(means) * 1e3, 3),
                    ],
                }
            )
    report = {
        "torch": torch.__version__,
        "machine": platform.machine(),
        "image": f"{args.size}x{args.size}, crop {args.crop}",
        "rounds": args.rounds,
        "parameters": {kind: count_parameters(encoders[kind]) for kind in args.kinds},
        "results": results,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(
        f"image encoders, {report['image']}, float32, torch {torch.__version__}, "
        f"{args.rounds} rounds: p50 of all calls, median of the rounds' means"
    )
    print(
        f"{'mode':<7}{'kind':<10}{'params':>12}{'threads':>9}{'batch':>7}"
        f"{'p50 ms':>10}{'ms/image':>10}{'mean ms':>10}"
    )
    for row in results:
        print(
            f"{row['mode']:<7}{row['kind']:<10}{report['parameters'][row['kind']]:>12,}"
            f"{row['threads']:>9}{row['batch']:>7}{row['ms_per_call_p50']:>10.3f}"
            f"{row['ms_per_image_p50']:>10.3f}{row['ms_per_call_mean']:>10.3f}"
        )


if __name__ == "__main__":
    main()
