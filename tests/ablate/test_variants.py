from __future__ import annotations

import dataclasses

import pytest

from vqbet_cli.ablate.variants import seeded_config, tokenizer_key, variants_from_options
from vqbet_cli.config import RunConfig
from vqbet_cli.errors import UsageError


def test_each_option_changes_one_thing_and_tokenizers_are_shared_where_equal() -> None:
    base = RunConfig(data="d.zarr")
    variants = variants_from_options(
        base, no_residual=True, beta=1.0, no_offset=True, chunk=3, data_fraction=0.5
    )
    names = [v.name for v in variants]
    assert names == ["base", "no-residual", "beta-1", "no-offset", "chunk-3", "data-0.5"]
    made = {v.name: seeded_config(v.change(base), 7, 123) for v in variants}
    assert made["no-residual"].tokenizer.layers == 1
    assert made["beta-1"].policy.beta == 1.0 and made["no-offset"].policy.offset is False
    assert made["chunk-3"].tokenizer.chunk == 3 and made["data-0.5"].data_fraction == 0.5
    for cfg in made.values():
        assert (cfg.train.seed, cfg.tokenizer.seed, cfg.train.steps) == (7, 7, 123)
        assert cfg.train.eval_every == 0
    assert base.tokenizer.layers == 2 and base.policy.beta == 0.1  # the base is untouched
    keys = {name: tokenizer_key(cfg) for name, cfg in made.items()}
    assert keys["base"] == keys["beta-1"] == keys["no-offset"]
    assert len({keys["base"], keys["no-residual"], keys["chunk-3"], keys["data-0.5"]}) == 4
    assert tokenizer_key(seeded_config(base, 8, 123)) != keys["base"]


def test_variants_that_change_nothing_or_a_baseline_base_are_refused() -> None:
    base = RunConfig(data="d.zarr")
    with pytest.raises(UsageError, match="at least one"):
        variants_from_options(base)
    with pytest.raises(UsageError, match="already"):
        variants_from_options(base, beta=base.policy.beta)
    for beta in (-1.0, float("inf"), float("nan")):
        with pytest.raises(UsageError, match="finite number >= 0"):
            variants_from_options(base, beta=beta)
    with pytest.raises(UsageError, match="bc"):
        variants_from_options(dataclasses.replace(base, method="bc"), beta=1.0)
    single = dataclasses.replace(base, tokenizer=dataclasses.replace(base.tokenizer, layers=1))
    with pytest.raises(UsageError, match="single VQ layer"):
        variants_from_options(single, no_residual=True)


def test_method_variants_train_each_other_method_on_the_base_config() -> None:
    from vqbet_cli.ablate.variants import method_variants

    base = RunConfig(data="d.zarr")
    variants = method_variants(base, ["vqbet", "bc", "diffusion-t"])
    assert [v.name for v in variants] == ["base", "bc", "diffusion-t"]
    assert [v.change(base).method for v in variants] == ["vqbet", "bc", "diffusion-t"]
    with pytest.raises(UsageError):
        method_variants(base, ["vqbet"])
    with pytest.raises(UsageError, match="unknown"):
        method_variants(base, ["gpt5"])


def test_methods_are_read_from_the_registry() -> None:
    from vqbet_cli.ablate.variants import method_variants, parse_methods
    from vqbet_cli.models.methods import method_names

    assert parse_methods(" bc, bet ,") == ["bc", "bet"]
    assert parse_methods("all") == method_names()
    base = RunConfig(data="d.zarr")
    # `all` compares every other method with the base's.
    names = [v.name for v in method_variants(base, parse_methods("all"))]
    assert names == ["base", *(m for m in method_names() if m != base.method)]
    with pytest.raises(UsageError, match="unknown method 'gpt5'"):
        parse_methods("bc,gpt5")
    with pytest.raises(UsageError, match="twice"):
        parse_methods("bc,bc")
