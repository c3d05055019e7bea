"""The one k-means: BeT's action bins and the residual-VQ codebooks' initialisation."""

from __future__ import annotations

import pytest
import torch

from vqbet_cli.models.kmeans import kmeans


def _clusters(seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    truth = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]], dtype=torch.float64)
    noise = 0.1 * torch.randn(3, 50, 2, generator=g, dtype=torch.float64)
    points = (truth[:, None] + noise).flatten(0, 1)
    return points, truth


def test_kmeans_finds_separated_clusters() -> None:
    points, truth = _clusters()
    centres = kmeans(points, 3, 100, torch.Generator().manual_seed(0))
    order = torch.argsort(centres[:, 0] + 2 * centres[:, 1])
    torch.testing.assert_close(centres[order], truth, atol=0.1, rtol=0)


def test_kmeans_converges_to_the_means_of_its_clusters() -> None:
    g = torch.Generator().manual_seed(2)
    points = torch.randn(400, 3, generator=g, dtype=torch.float64)
    centres = kmeans(points, 5, 300, torch.Generator().manual_seed(0))
    assign = torch.cdist(points, centres).argmin(1)
    for c in range(5):
        torch.testing.assert_close(centres[c], points[assign == c].mean(0))


def test_the_same_seed_gives_the_same_centres_and_another_seed_may_not() -> None:
    points = torch.randn(300, 4, generator=torch.Generator().manual_seed(0))
    first = kmeans(points, 8, 50, torch.Generator().manual_seed(5))
    again = kmeans(points, 8, 50, torch.Generator().manual_seed(5))
    assert torch.equal(first, again)
    assert not torch.equal(first, kmeans(points, 8, 50, torch.Generator().manual_seed(6)))


def test_kmeans_takes_repeated_points() -> None:
    # Repeated rows (a robot at rest repeats its chunk) round some distances below zero.
    g = torch.Generator().manual_seed(1)
    rows = torch.randn(50, 10, generator=g, dtype=torch.float64) * 7.3
    points = rows.repeat_interleave(5, dim=0)
    centres = kmeans(points, 24, 100, torch.Generator().manual_seed(0))
    assert centres.shape == (24, 10) and torch.isfinite(centres).all()
    assert len(torch.unique(centres, dim=0)) == 24  # no two bins coincide


def test_fewer_distinct_points_than_centres_repeat_points() -> None:
    points = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    centres = kmeans(points, 4, 20, torch.Generator().manual_seed(0))
    assert centres.shape == (4, 2)
    assert {tuple(row) for row in centres.tolist()} == {(0.0, 0.0), (1.0, 1.0)}


def test_an_emptied_cluster_takes_the_farthest_point(monkeypatch: pytest.MonkeyPatch) -> None:
    from vqbet_cli.models import kmeans as module

    # Seeded with one centre twice, the second starts empty: it must move to the point
    # farthest from its centre (11), not stay where it began.
    start = torch.tensor([[0.0], [0.0], [10.0]], dtype=torch.float64)
    monkeypatch.setattr(module, "_seed", lambda x, k, generator: start.clone())
    points = torch.tensor([[0.0], [0.0], [0.0], [10.0], [11.0]], dtype=torch.float64)
    centres = kmeans(points, 3, 20)
    assert centres[:, 0].tolist() == [0.0, 11.0, 10.0]


def test_kmeans_keeps_the_points_dtype_and_ignores_an_autocast() -> None:
    points = torch.randn(200, 6, generator=torch.Generator().manual_seed(3))
    plain = kmeans(points, 4, 30, torch.Generator().manual_seed(0))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        autocast = kmeans(points, 4, 30, torch.Generator().manual_seed(0))
    assert plain.dtype == autocast.dtype == torch.float32
    assert torch.equal(plain, autocast)


def test_kmeans_refuses_no_points() -> None:
    with pytest.raises(ValueError, match="k-means needs points"):
        kmeans(torch.zeros(0, 2), 3, 10)
