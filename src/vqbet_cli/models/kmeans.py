"""k-means: BeT's action bins and the initial codewords of the residual-VQ codebooks."""

from __future__ import annotations

import torch


def kmeans(
    points: torch.Tensor, k: int, iters: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Centres (k, D) of points (N, D) by k-means++ seeding and at most `iters` Lloyd
    iterations, in the points' dtype and on their device.

    Computed in float64 whatever the points' dtype or an autocast around the call. The
    random draws come from `generator` (a CPU one; None: torch's global generator), so the
    same points and seed give the same centres. Stops when the assignments no longer change,
    each centre then the mean of the points nearest to it; an emptied cluster is moved to
    the point farthest from its centre. With fewer distinct points than k, some centres
    repeat a point.
    """
    if points.ndim != 2 or len(points) == 0 or k < 1:
        raise ValueError(f"k-means needs points (N >= 1, D) and k >= 1, got {points.shape}, {k}")
    with torch.no_grad(), torch.autocast(points.device.type, enabled=False):
        x = points.detach().to(torch.float64)
        centres = _seed(x, k, generator)
        assign = torch.full((len(x),), -1, dtype=torch.long, device=x.device)
        for _ in range(iters):
            dist = _sq_distances(x, centres)
            new = dist.argmin(1)
            if torch.equal(new, assign):
                break
            assign = new
            counts = torch.bincount(assign, minlength=k)
            sums = torch.zeros_like(centres).index_add_(0, assign, x)
            means = sums / counts.clamp(min=1)[:, None]
            centres = torch.where((counts > 0)[:, None], means, centres)
            empty = (counts == 0).nonzero().flatten().tolist()
            if empty:
                gaps = dist.gather(1, assign[:, None]).squeeze(1)
                for c in empty:
                    far = int(gaps.argmax())
                    centres[c], gaps[far] = x[far], 0.0
                    # Unassigned: the next iteration assigns it again and updates the
                    # means before the assignments can count as settled.
                    assign[far] = -1
    return centres.to(points.dtype)


def _seed(x: torch.Tensor, k: int, generator: torch.Generator | None) -> torch.Tensor:
    """k-means++: each further centre a point drawn with probability proportional to its
    squared distance to the nearest centre so far (uniformly once every point is a centre)."""
    n = len(x)
    centres = x.new_empty(k, x.shape[1])
    closest = torch.zeros(n, dtype=x.dtype, device=x.device)
    for i in range(k):
        u = float(torch.rand((), generator=generator, dtype=torch.float64, device="cpu"))
        cumulative = closest.cumsum(0)
        total = float(cumulative[-1])
        if total > 0:
            pick = int(torch.searchsorted(cumulative, u * total, right=True))
            # Rounding can put u * total at the very end: take the last point of weight > 0.
            pick = min(pick, int(closest.nonzero().max()))
        else:
            pick = min(int(u * n), n - 1)
        centres[i] = x[pick]
        distance = _sq_distances(x, centres[i : i + 1])[:, 0]
        closest = distance if i == 0 else torch.minimum(closest, distance)
    return centres


def _sq_distances(points: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Squared distances (N, k) between rows of points (N, D) and centres (k, D)."""
    expanded = (
        points.pow(2).sum(1)[:, None] - 2.0 * points @ centres.T + centres.pow(2).sum(1)[None]
    )
    # The expansion rounds a point's distance to itself (repeated rows are common: a robot
    # at rest repeats its chunk) to about -1e-14 as often as to +1e-14; the k-means++
    # weights must be >= 0.
    return expanded.clamp(min=0.0)
