"""The sampling graphs compute what `VQBeT.predict` computes with the same uniforms."""

from __future__ import annotations

import pytest
import torch

from tests.models.tiny import tiny_vqbet
from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.models.sampling_graph import FusedSampling, GeneralSampling, sampling_module
from vqbet_cli.models.vqbet import VQBeT


def _model(offset: bool = True, autoregressive: bool = False, layers: int = 2) -> VQBeT:
    model = tiny_vqbet(chunk=3, layers=layers, offset=offset, autoregressive=autoregressive)
    tok = model.tokenizer
    model.double().eval()
    tok.double().eval()
    # Non-trivial normalisers, so the folded (un)normalisation is exercised.
    model.obs_normalizer.mean.copy_(torch.linspace(-3, 3, 5))
    model.obs_normalizer.std.copy_(torch.linspace(0.5, 4, 5))
    tok.normalizer.mean.copy_(torch.tensor([10.0, -20.0]))
    tok.normalizer.std.copy_(torch.tensor([3.0, 0.25]))
    return model


def _inputs(rows: int = 256, layers: int = 2) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(rows, 3, 5, generator=gen, dtype=torch.float64) * 3
    uniforms = torch.rand(rows, layers, generator=gen, dtype=torch.float64)
    return obs, uniforms, torch.tensor(1.5, dtype=torch.float64)


@pytest.mark.parametrize(("offset", "layers"), [(True, 2), (False, 2), (True, 1)])
def test_fused_sampling_equals_the_model(offset: bool, layers: int) -> None:
    model = _model(offset, layers=layers)
    obs, uniforms, temperature = _inputs(layers=layers)
    expected_chunks, expected_codes = model.predict(obs, 1.5, uniforms=uniforms)
    with torch.no_grad():
        fused = sampling_module(model)
        traced = compile_for_inference(fused, (obs, uniforms, temperature))
        for graph in (fused, traced):
            chunks, codes = graph(obs, uniforms, temperature)
            assert torch.equal(codes, expected_codes)
            torch.testing.assert_close(chunks, expected_chunks, rtol=1e-12, atol=1e-12)
    assert isinstance(fused, FusedSampling)
    # The draws are not all alike: the comparison covers several code combinations.
    assert len(torch.unique(expected_codes, dim=0)) > 2


def test_autoregressive_and_masked_models_take_the_general_path() -> None:
    obs, uniforms, temperature = _inputs()
    model = _model(autoregressive=True)
    graph = sampling_module(model)
    assert isinstance(graph, GeneralSampling)
    with torch.no_grad():
        chunks, codes = graph(obs, uniforms, temperature)
    expected_chunks, expected_codes = model.predict(obs, 1.5, uniforms=uniforms)
    assert torch.equal(codes, expected_codes)
    torch.testing.assert_close(chunks, expected_chunks, rtol=1e-12, atol=1e-12)
    masked = _model()
    masked.allowed_codes = torch.ones(16, dtype=torch.bool)
    assert isinstance(sampling_module(masked), GeneralSampling)
