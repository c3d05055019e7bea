from __future__ import annotations

import torch

from vqbet_cli.models.rvq import EMACodebook, ResidualVQ


def test_decoding_the_chosen_codes_gives_the_quantised_output() -> None:
    torch.manual_seed(0)
    rvq = ResidualVQ(layers=3, codebook_size=8, dim=4)
    x = torch.randn(64, 4)
    rvq.train()
    rvq(x)  # initialise the codebooks from the data
    rvq.eval()
    z_q, codes, _ = rvq(x)
    assert codes.shape == (64, 3)
    torch.testing.assert_close(z_q, rvq.decode_codes(codes))


def test_each_layer_quantises_the_residual_of_the_previous_ones() -> None:
    torch.manual_seed(1)
    rvq = ResidualVQ(layers=2, codebook_size=4, dim=2)
    x = torch.randn(100, 2)
    rvq.train()
    rvq(x)
    rvq.eval()
    _, codes, _ = rvq(x)
    first = rvq.codebooks[0]
    assert torch.equal(codes[:, 0], first.assign(x))
    residual = x - first.lookup(codes[:, 0])
    assert torch.equal(codes[:, 1], rvq.codebooks[1].assign(residual))
    # A second layer can only bring the quantised vector closer on average.
    one = (x - first.lookup(codes[:, 0])).norm(dim=1).mean()
    two = (x - rvq.decode_codes(codes)).norm(dim=1).mean()
    assert two < one


def test_ema_moves_codewords_toward_their_assigned_inputs() -> None:
    book = EMACodebook(codebook_size=2, dim=2, decay=0.5, kmeans_init=False)
    book.embed.copy_(torch.tensor([[0.0, 0.0], [10.0, 10.0]]))
    book.embed_avg.copy_(book.embed)
    inputs = torch.tensor([[1.0, 1.0], [1.0, 1.0], [9.0, 11.0]])
    codes = book.assign(inputs)
    assert codes.tolist() == [0, 0, 1]
    before = book.embed.clone()
    book.ema_update(inputs, codes)
    target = torch.tensor([[1.0, 1.0], [9.0, 11.0]])
    assert ((book.embed - target).norm(dim=1) < (before - target).norm(dim=1)).all()


def test_dead_codes_are_reseeded_from_the_inputs() -> None:
    book = EMACodebook(
        codebook_size=3, dim=2, decay=0.5, kmeans_init=False, dead_code_threshold=0.1
    )
    book.embed.copy_(torch.tensor([[0.0, 0.0], [1.0, 1.0], [100.0, 100.0]]))
    book.embed_avg.copy_(book.embed)
    inputs = torch.tensor([[0.1, 0.0], [1.0, 0.9]] * 8)
    for _ in range(6):  # code 2 is never used: its EMA count decays below the threshold
        book.ema_update(inputs, book.assign(inputs), torch.Generator().manual_seed(0))
    assert book.embed[2].abs().max() < 2.0  # re-seeded at one of the inputs
    assert any(torch.allclose(book.embed[2], row) for row in inputs)


def test_kmeans_init_puts_codes_on_the_clusters() -> None:
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    x = torch.cat([c + 0.1 * torch.randn(50, 2, generator=g) for c in centres])
    book = EMACodebook(codebook_size=3, dim=2)
    assert not bool(book.initialised)
    book.init_from(x, g)
    distance = torch.cdist(centres, book.embed).min(dim=1).values
    assert (distance < 0.2).all() and bool(book.initialised)
    assert book.embed.dtype == torch.float32


def test_straight_through_gradient_reaches_the_encoder_output() -> None:
    rvq = ResidualVQ(layers=2, codebook_size=4, dim=3)
    x = torch.randn(16, 3, requires_grad=True)
    z_q, _, commitment = rvq(x)
    (z_q.sum() + commitment).backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
