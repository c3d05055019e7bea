from __future__ import annotations

import math

import pytest
import torch

from vqbet_cli.models.heads import CodeHeads, OffsetHead, focal_loss


def test_focal_loss_matches_a_hand_computed_value() -> None:
    logits = torch.tensor([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    target = torch.tensor([0, 2])
    # Row 0: p = e^2 / (e^2 + 2); row 1: p = 1 / (e + 2).
    p0 = math.exp(2) / (math.exp(2) + 2)
    p1 = 1 / (math.e + 2)
    expected = (-((1 - p0) ** 2) * math.log(p0) - (1 - p1) ** 2 * math.log(p1)) / 2
    assert abs(float(focal_loss(logits, target, gamma=2.0)) - expected) < 1e-6


def test_focal_loss_with_gamma_zero_is_cross_entropy() -> None:
    logits, target = torch.randn(8, 5), torch.randint(0, 5, (8,))
    torch.testing.assert_close(
        focal_loss(logits, target, 0.0), torch.nn.functional.cross_entropy(logits, target)
    )


def test_autoregressive_heads_condition_on_earlier_codes() -> None:
    torch.manual_seed(0)
    heads = CodeHeads(features=4, layers=2, codebook_size=3, hidden=8, autoregressive=True)
    feats = torch.randn(2, 4)
    a = heads.logits(feats, torch.tensor([[0, 0], [0, 0]]))[1]
    b = heads.logits(feats, torch.tensor([[1, 0], [2, 0]]))[1]
    assert not torch.allclose(a, b)
    independent = CodeHeads(4, 2, 3, 8, autoregressive=False)
    torch.testing.assert_close(
        independent.logits(feats, torch.tensor([[0, 0], [0, 0]]))[1],
        independent.logits(feats, torch.tensor([[1, 0], [2, 0]]))[1],
    )


def test_argmax_sampling_is_deterministic_and_multinomial_follows_the_seed() -> None:
    heads = CodeHeads(4, 2, 5, 8, autoregressive=False)
    feats = torch.randn(6, 4)
    assert torch.equal(heads.sample(feats, 0.0, None), heads.sample(feats, 0.0, None))
    a = heads.sample(feats, 1.0, torch.Generator().manual_seed(3))
    b = heads.sample(feats, 1.0, torch.Generator().manual_seed(3))
    assert torch.equal(a, b) and a.shape == (6, 2)


def test_offsets_of_the_chosen_codes_are_summed() -> None:
    head = OffsetHead(features=3, layers=2, codebook_size=4, flat_action=2, hidden=8)
    feats = torch.randn(1, 3)
    table = head.net(feats).view(1, 2, 4, 2)
    out = head(feats, torch.tensor([[1, 3]]))
    torch.testing.assert_close(out[0], table[0, 0, 1] + table[0, 1, 3])


def _favouring(heads: CodeHeads, codes: tuple[int, ...]) -> None:
    """Bias each layer's head hard towards `codes` (its last bias), whatever the features."""
    with torch.no_grad():
        for head, code in zip(heads.heads, codes, strict=True):
            head[-1].bias.zero_()
            head[-1].bias[code] = 8.0


@pytest.mark.parametrize("autoregressive", [False, True])
def test_masked_combinations_are_never_sampled(autoregressive: bool) -> None:
    torch.manual_seed(0)
    k = 4
    heads = CodeHeads(6, 2, k, 16, autoregressive)
    _favouring(heads, (1, 2))  # (1, 2) is by far the likeliest combination
    allowed = torch.ones(k * k, dtype=torch.bool)
    dead = [1 * k + 2, 1 * k + 0, 3 * k + 3]
    allowed[dead] = False
    feats = torch.randn(4000, 6)
    uniforms = torch.rand(4000, 2, generator=torch.Generator().manual_seed(1))
    free = heads.sample(feats, 1.0, uniforms=uniforms)
    assert (free[:, 0] * k + free[:, 1] == 1 * k + 2).float().mean() > 0.5
    for kwargs in (
        {"uniforms": uniforms},
        {"generator": torch.Generator().manual_seed(2)},
        {"uniforms": uniforms, "temperature": 0.0},
    ):
        temperature = kwargs.pop("temperature", 1.0)
        codes = heads.sample(feats, temperature, allowed=allowed, **kwargs)
        index = codes[:, 0] * k + codes[:, 1]
        assert not torch.isin(index, torch.tensor(dead)).any()
        assert len(torch.unique(index)) >= (1 if temperature == 0 else 3)


def test_masking_independent_layers_samples_the_renormalised_product() -> None:
    torch.manual_seed(0)
    k = 3
    heads = CodeHeads(5, 2, k, 8, autoregressive=False)
    feats = torch.randn(1, 5).expand(200000, 5)
    allowed = torch.tensor([1, 0, 1, 1, 1, 0, 0, 1, 1], dtype=torch.bool)
    p0, p1 = (torch.softmax(lg[0], -1) for lg in heads.logits(feats[:1]))
    joint = (p0[:, None] * p1[None, :]).flatten() * allowed
    joint = joint / joint.sum()
    codes = heads.sample(feats, 1.0, uniforms=torch.rand(200000, 2))
    masked = heads.sample(feats, 1.0, uniforms=torch.rand(200000, 2), allowed=allowed)
    freq = torch.bincount(masked[:, 0] * k + masked[:, 1], minlength=k * k).double() / 200000
    torch.testing.assert_close(freq, joint.double(), atol=5e-3, rtol=0)
    assert codes.shape == masked.shape
