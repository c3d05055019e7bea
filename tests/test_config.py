"""Run configs: wrong types and out-of-range values are refused with the field's name."""

from __future__ import annotations

import pytest

from vqbet_cli.config import DiffusionConfig, RunConfig, from_dict
from vqbet_cli.errors import UsageError
from vqbet_cli.models.policy import SamplingConfig


def _load(data: dict) -> RunConfig:
    cfg = from_dict(RunConfig, data)
    cfg.validate()
    return cfg


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"policy": {"n_layer": "two"}}, "VQBeTConfig.n_layer must be an integer, not 'two'"),
        ({"policy": {"n_layer": 2.5}}, "VQBeTConfig.n_layer must be an integer"),
        ({"train": {"lr": "fast"}}, "TrainConfig.lr must be a number, not 'fast'"),
        ({"policy": {"offset": 1}}, "VQBeTConfig.offset must be true or false"),
        ({"train": {"steps": True}}, "TrainConfig.steps must be an integer"),
        ({"policy": {"offset_codes": 3}}, "VQBeTConfig.offset_codes must be a string"),
        ({"policy": 5}, "RunConfig.policy must be a mapping"),
        ({"diffusion": {"hidden": "wide"}}, "DiffusionConfig.hidden must be an integer"),
        ({"diffusion": {"width": 64}}, "unknown DiffusionConfig field"),
        ({"diffusion": []}, "RunConfig.diffusion must be a mapping"),
    ],
)
def test_a_value_of_the_wrong_type_names_its_field(data: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        from_dict(RunConfig, data)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"policy": {"dropout": 1.5}}, r"VQBeTConfig.dropout must be in \[0, 1\)"),
        ({"policy": {"beta": -1.0}}, "VQBeTConfig.beta must be a finite number >= 0"),
        ({"policy": {"offset_weight": float("inf")}}, "VQBeTConfig.offset_weight"),
        ({"train": {"lr": 0.0}}, "TrainConfig.lr must be a finite number > 0"),
        ({"train": {"lr": float("nan")}}, "TrainConfig.lr"),
        ({"train": {"grad_clip": -1.0}}, "TrainConfig.grad_clip"),
        ({"train": {"holdout_fraction": 1.0}}, "TrainConfig.holdout_fraction"),
        ({"tokenizer": {"lr": -3e-3}}, "TokenizerConfig.lr"),
        ({"tokenizer": {"commitment_weight": float("nan")}}, "TokenizerConfig.commitment"),
        ({"bet": {"dropout": -0.1}}, "BeTConfig.dropout"),
        ({"bc": {"dropout": 1.0}}, "BCConfig.dropout"),
        ({"train": {"seed": -1}}, "TrainConfig.seed must be a finite number >= 0"),
        ({"tokenizer": {"seed": -1}}, "TokenizerConfig.seed"),
        ({"bet": {"kmeans_seed": -1}}, "BeTConfig.kmeans_seed"),
    ],
)
def test_a_value_out_of_range_is_refused(data: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        _load(data)


def test_well_typed_values_load_as_written() -> None:
    cfg = _load(
        {
            "policy": {"n_layer": 4, "offset_weight": 10, "autoregressive": True},
            "train": {"lr": "3e-4", "grad_clip": 0},  # YAML 1.1 reads 3e-4 as a string
        }
    )
    assert cfg.policy.n_layer == 4 and cfg.policy.autoregressive is True
    # An integer where a number belongs stays as written, so saved configs hash the same.
    assert cfg.policy.offset_weight == 10 and isinstance(cfg.policy.offset_weight, int)
    assert cfg.train.lr == pytest.approx(3e-4) and isinstance(cfg.train.lr, float)
    assert cfg.train.grad_clip == 0


def test_optional_fields_take_none_or_their_type() -> None:
    assert from_dict(SamplingConfig, {"action_horizon": None}).action_horizon is None
    assert from_dict(SamplingConfig, {"action_horizon": 4}).action_horizon == 4
    with pytest.raises(UsageError, match="SamplingConfig.action_horizon must be an integer"):
        from_dict(SamplingConfig, {"action_horizon": "four"})
    with pytest.raises(UsageError, match="DiffusionConfig.hidden must be an integer"):
        from_dict(DiffusionConfig, {"hidden": "wide"})


def test_every_method_config_is_a_typed_section_of_the_run_config() -> None:
    from vqbet_cli.models.methods import METHODS

    cfg = RunConfig()
    for method in METHODS.values():
        assert isinstance(getattr(cfg, method.section), method.config_class), method.name


def test_a_diffusion_section_loads_typed_and_its_method_sets_the_backbone() -> None:
    from vqbet_cli.models.methods import get_method

    # A run config saved before the section was typed: empty, or the fields set.
    assert _load({"diffusion": {}}).diffusion == DiffusionConfig()
    cfg = _load({"method": "diffusion-t", "diffusion": {"hidden": 64, "n_head": 2}})
    assert cfg.diffusion.hidden == 64 and cfg.diffusion.backbone == "conv"
    mcfg = get_method("diffusion-t").config(cfg)
    assert mcfg.backbone == "transformer" and mcfg.hidden == 64
    assert get_method("diffusion-c").config(cfg).backbone == "conv"


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"backbone": "mlp"}, "DiffusionConfig.backbone must be one of conv, transformer"),
        ({"scheduler": "euler"}, "DiffusionConfig.scheduler must be one of ddim, ddpm"),
        ({"beta_schedule": "cosine"}, "DiffusionConfig.beta_schedule must be one of"),
        ({"inference_steps": 200}, "inference_steps must be <= train_steps"),
        ({"hidden": 60}, "hidden must be a multiple of groups"),
        ({"kernel": 4}, "kernel must be odd"),
        ({"chunk": 0}, "DiffusionConfig.chunk must be >= 1"),
        ({"dropout": 1.0}, "DiffusionConfig.dropout"),
    ],
)
def test_a_diffusion_value_out_of_range_is_refused(fields: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        DiffusionConfig(**fields).validate()
