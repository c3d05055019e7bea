from __future__ import annotations

import pytest
import torch

from vqbet_cli.models.gpt import GPT


def _gpt(n_layer: int = 3, dropout: float = 0.0) -> GPT:
    torch.manual_seed(0)
    gpt = GPT(input_dim=5, block_size=4, n_layer=n_layer, n_head=2, n_embd=8, dropout=dropout)
    with torch.no_grad():
        gpt.pos.normal_()  # the zero init would hide a position mix-up
    return gpt.double()


@pytest.mark.parametrize("tokens", [1, 3, 4])
@pytest.mark.parametrize("n_layer", [0, 1, 3])
def test_last_features_are_the_last_position_of_the_full_pass(tokens: int, n_layer: int) -> None:
    gpt = _gpt(n_layer).eval()
    x = torch.randn(6, tokens, 5, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(gpt.last_features(x), gpt(x)[:, -1])


def test_last_features_in_training_mode_take_the_full_pass_with_its_dropout() -> None:
    gpt = _gpt(dropout=0.5).train()
    x = torch.randn(6, 4, 5, dtype=torch.float64)
    torch.manual_seed(3)
    a = gpt.last_features(x)
    torch.manual_seed(3)
    b = gpt(x)[:, -1]
    torch.testing.assert_close(a, b)
