import pytest
import torch

from vqbet_cli.models.gpt import GPT, LastFeatures


def small_gpt(dropout: float = 0.0) -> GPT:
    torch.manual_seed(0)
    gpt = GPT(input_dim=7, block_size=5, n_layer=3, n_head=2, n_embd=8, dropout=dropout)
    # Random biases and norms too, so that no part of the last block is a no-op.
    with torch.no_grad():
        for param in gpt.parameters():
            param.add_(0.3 * torch.randn_like(param))
    return gpt.double().eval()


@pytest.mark.parametrize("batch,tokens", [(1, 5), (4, 5), (3, 2), (2, 1)])
def test_last_features_equal_the_last_position_of_the_full_pass(batch: int, tokens: int) -> None:
    gpt = small_gpt()
    x = torch.randn(batch, tokens, 7, dtype=torch.float64)
    full = gpt(x)
    last = gpt.last_features(x)
    assert last.shape == (batch, 8)
    torch.testing.assert_close(last, full[:, -1], rtol=0, atol=1e-12)


def test_last_features_see_every_earlier_position_and_no_later_one() -> None:
    gpt = small_gpt()
    x = torch.randn(1, 5, 7, dtype=torch.float64)
    changed_first = x.clone()
    changed_first[0, 0] += 1.0
    assert not torch.allclose(gpt.last_features(x), gpt.last_features(changed_first))
    # The full pass stays causal: position 3 does not see position 4.
    changed_last = x.clone()
    changed_last[0, 4] += 1.0
    torch.testing.assert_close(gpt(x)[:, :4], gpt(changed_last)[:, :4], rtol=0, atol=1e-12)


def test_last_features_module_traces_to_the_same_values() -> None:
    gpt = small_gpt()
    x = torch.randn(2, 5, 7, dtype=torch.float64)
    traced = torch.jit.trace(LastFeatures(gpt).eval(), (x,))
    torch.testing.assert_close(traced(x), gpt(x)[:, -1], rtol=0, atol=1e-12)


def test_too_many_tokens_are_refused() -> None:
    with pytest.raises(ValueError, match="block size"):
        small_gpt().last_features(torch.randn(1, 6, 7, dtype=torch.float64))
