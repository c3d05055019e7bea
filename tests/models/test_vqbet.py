from __future__ import annotations

import pytest
import torch

from tests.models.tiny import tiny_vqbet
from vqbet_cli.config import VQBeTConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.vqbet import VQBeT


def _model(offset_codes: str, autoregressive: bool = False) -> VQBeT:
    return tiny_vqbet(offset_codes=offset_codes, autoregressive=autoregressive)


def _batch() -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(1)
    return torch.randn(6, 3, 5, generator=gen), torch.randn(6, 3, 2, 2, generator=gen)


def test_sampled_offset_codes_are_the_only_difference(monkeypatch: pytest.MonkeyPatch) -> None:
    obs, chunks = _batch()
    true_model, sampled_model = _model("true"), _model("sampled")
    sampled_model.load_state_dict(true_model.state_dict())
    true_loss, true_metrics = true_model.loss(obs, chunks)
    sampled_loss, sampled_metrics = sampled_model.loss(obs, chunks)
    # Code losses do not depend on how the offset is trained; the offset loss does.
    assert sampled_metrics["code0_focal"] == true_metrics["code0_focal"]
    assert sampled_metrics["offset_l1"] != true_metrics["offset_l1"]
    # Drawing the target's own codes gives back the true-code loss exactly.
    monkeypatch.setattr(
        VQBeT, "_sample", lambda self, feats, logits: self.tokenizer.encode(chunks.flatten(0, 1))
    )
    torch.testing.assert_close(sampled_model.loss(obs, chunks)[0], true_loss)
    assert float(sampled_loss.detach()) != float(true_loss.detach())


@pytest.mark.parametrize("autoregressive", [False, True])
def test_offset_codes_follow_the_predicted_distribution(autoregressive: bool) -> None:
    model = _model("sampled", autoregressive)
    feats = torch.zeros(4000, 16)
    logits = [torch.tensor([[4.0, 0.0, 0.0, 0.0]]).expand(4000, 4) for _ in range(2)]
    if autoregressive:
        # The autoregressive heads draw from their own logits: check the draw is legal.
        codes = model._sample(feats, logits)
        assert codes.shape == (4000, 2) and int(codes.max()) < 4
        return
    torch.manual_seed(0)
    codes = model._sample(feats, logits)
    expected = torch.e**4 / (torch.e**4 + 3)
    share = float((codes[:, 0] == 0).float().mean())
    assert abs(share - expected) < 0.03


def test_unknown_offset_codes_are_refused() -> None:
    with pytest.raises(UsageError, match="offset_codes"):
        VQBeTConfig(offset_codes="predicted").validate()


def test_training_decodes_through_a_table_of_every_code_combination() -> None:
    model = _model("sampled")  # 4 codes x 2 layers: 16 combinations, fewer than 18 rows
    tok = model.tokenizer
    codes = torch.randint(0, 4, (18, 2), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(model._decode_frozen(codes), tok.decode(codes))
    table = model.__dict__["_decoded"]
    assert table.shape == (16, tok.cfg.chunk * tok.action_dim) and not table.requires_grad
    assert not any("decoded" in key for key in model.state_dict())
    # Rebuilt where the decoder moves to another precision.
    tok.double()
    assert model._decode_frozen(codes).dtype == torch.float64
    # Fewer rows than combinations: decoded directly, no table needed.
    fresh = _model("sampled")
    torch.testing.assert_close(fresh._decode_frozen(codes[:3]), fresh.tokenizer.decode(codes[:3]))
    assert "_decoded" not in fresh.__dict__
