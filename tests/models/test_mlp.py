"""The one MLP builder: its layout, and the weight names saved artefacts hold."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tests.models.tiny import tiny_vqbet
from vqbet_cli.config import BCConfig, BeTConfig, DiffusionConfig
from vqbet_cli.models.baselines.bc import BCPolicy
from vqbet_cli.models.baselines.bet import BeTPolicy
from vqbet_cli.models.baselines.diffusion import DiffusionPolicy
from vqbet_cli.models.mlp import mlp


def _kinds(net: nn.Sequential) -> list[str]:
    return [type(module).__name__ for module in net]


def test_hidden_layers_take_the_activation_and_dropout_the_output_layer_none() -> None:
    assert _kinds(mlp([4, 8, 8, 2], nn.ReLU)) == ["Linear", "ReLU", "Linear", "ReLU", "Linear"]
    assert _kinds(mlp([4, 8, 2], dropout=0.1)) == ["Linear", "GELU", "Dropout", "Linear"]
    assert _kinds(mlp([4, 2])) == ["Linear"]
    linear = [m for m in mlp([4, 8, 6, 2]) if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [(4, 8), (8, 6), (6, 2)]


def test_an_output_dropout_follows_the_output_layer_even_at_zero() -> None:
    net = mlp([4, 16, 4], output_dropout=0.0)
    assert _kinds(net) == ["Linear", "GELU", "Linear", "Dropout"]
    assert _kinds(mlp([4, 16, 4], output_dropout=0.2, dropout=0.2)) == [
        "Linear",
        "GELU",
        "Dropout",
        "Linear",
        "Dropout",
    ]


def test_it_draws_the_initial_weights_as_the_layers_built_one_by_one() -> None:
    # Retraining from a seed gives the weights it gave before the builder existed.
    torch.manual_seed(0)
    built = mlp([5, 7, 7, 3], nn.Mish).state_dict()
    torch.manual_seed(0)
    by_hand = nn.Sequential(
        nn.Linear(5, 7), nn.Mish(), nn.Linear(7, 7), nn.Mish(), nn.Linear(7, 3)
    ).state_dict()
    assert list(built) == list(by_hand)
    assert all(torch.equal(built[name], by_hand[name]) for name in built)


def test_an_mlp_needs_an_input_and_an_output() -> None:
    with pytest.raises(ValueError, match="input and an output"):
        mlp([4])


def _mlp_weights(model: nn.Module) -> set[str]:
    """The names of the Linear weights inside the model's MLPs (Sequentials)."""
    return {
        name
        for name, _ in model.named_parameters()
        if name.endswith(".weight") and name.split(".")[-2].isdigit()
    }


def test_every_model_keeps_the_weight_names_of_its_saved_artefacts() -> None:
    vqbet = tiny_vqbet(chunk=2, layers=2, offset=True)
    assert _mlp_weights(vqbet.tokenizer) == {
        f"{part}.{index}.weight" for part in ("encoder", "decoder") for index in (0, 2, 4)
    }
    assert _mlp_weights(vqbet) == {
        *(f"code_heads.heads.{layer}.{index}.weight" for layer in (0, 1) for index in (0, 2, 4)),
        *(f"offset_head.net.{index}.weight" for index in (0, 2, 4)),
        "gpt.blocks.0.mlp.0.weight",
        "gpt.blocks.0.mlp.2.weight",
    }
    bc = BCPolicy(BCConfig(obs_window=2, chunk=2, hidden=8, layers=2, dropout=0.1), 3, 2)
    assert _mlp_weights(bc) == {"net.0.weight", "net.3.weight", "net.6.weight"}
    bc = BCPolicy(BCConfig(obs_window=2, chunk=2, hidden=8, layers=2, dropout=0.0), 3, 2)
    assert _mlp_weights(bc) == {"net.0.weight", "net.2.weight", "net.4.weight"}
    bet = BeTPolicy(
        BeTConfig(obs_window=2, chunk=2, bins=3, n_layer=1, n_head=2, n_embd=8, head_hidden=8),
        3,
        2,
    )
    assert _mlp_weights(bet) == {
        *(f"{head}.{index}.weight" for head in ("bin_head", "offset_head") for index in (0, 2, 4)),
        "gpt.blocks.0.mlp.0.weight",
        "gpt.blocks.0.mlp.2.weight",
    }
    small = {"obs_window": 2, "chunk": 4, "hidden": 16, "train_steps": 4, "inference_steps": 2}
    conv = DiffusionPolicy(DiffusionConfig(backbone="conv", groups=4, levels=1, **small), 3, 2)
    assert {"net.step.mlp.0.weight", "net.step.mlp.2.weight"} <= _mlp_weights(conv)
    transformer = DiffusionPolicy(
        DiffusionConfig(backbone="transformer", n_layer=1, n_head=2, **small), 3, 2
    )
    assert {
        "net.step.mlp.0.weight",
        "net.step.mlp.2.weight",
        "net.cond_mlp.0.weight",
        "net.cond_mlp.2.weight",
    } <= _mlp_weights(transformer)
